"""A real Dask cluster for the tests: a `dask scheduler` and `dask worker` processes, started and ended here."""
from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DASK = str(Path(sys.executable).parent / "dask")


def env() -> dict[str, str]:
    """The environment of the test's subprocesses: the project importable, output unbuffered."""
    return {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def dask_cluster(work: Path, workers: int = 2) -> Iterator[tuple[str, list[subprocess.Popen]]]:
    """A scheduler and ``workers`` single-threaded workers started in the folder ``work`` (no fmus/ and no source
    tree there: the FMUs come with the tasks); yields the scheduler's address and the worker processes, once every
    worker has joined, and ends whatever is still running."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    cluster_env = {**env(), "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1"}
    work.mkdir(parents=True, exist_ok=True)
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address",
                               ":0", "--no-show"], env=cluster_env, cwd=work, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(workers):
            procs.append(subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-nanny",
                                           "--no-dashboard"], env=cluster_env, cwd=work, stderr=subprocess.DEVNULL))
        from dask.distributed import Client
        with Client(address, timeout=30) as c:
            c.wait_for_workers(workers, timeout=60)
        yield address, procs[1:]
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=30)
