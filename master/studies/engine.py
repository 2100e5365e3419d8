"""The Dask engine of studies, compare and tune: planned runs as tasks, each returning a row.

Each run is one task, :func:`execute_run`, which runs the co-simulation in the worker and
returns a row: the run's id, controller, scenario, the values it varies, status, message, wall
time and every metric of :mod:`master.results.metrics` (``rms_e_steady[1]``, ...).

- **The FMUs travel with the tasks.** The client submits the bytes of each FMU file with its
  sha256 once, as a task every run depends on (so the scheduler recomputes it when every
  worker that held it has died); a worker fetches it once, checks the hash and keeps the file
  in a per-process folder (:data:`_WORKER_FMUS`), so a worker needs only the installed
  package, not the build or the source tree. A run's ``RunSpec.fmi_version`` chooses the
  files (the FMI 2.0 FMUs of the FMU folder, or the FMI 3.0 ones of its ``fmi3`` subfolder)
  and the instance class (:func:`master.cosim.instance_class`). It instantiates each FMU once and
  reuses the instance for every run (``run(instances=...)``: fmi2Reset or fmi3Reset, then the
  run's start values),
  which costs far less than a fresh instance (``python -m benchmarks.study_throughput``
  prints both); after a run that did not end ok the instances are freed and the next run
  gets fresh ones.
- **Failures are rows.** A run that fails or diverges returns its status and message; an
  exception in the task becomes a ``failed`` row (:func:`failed_row`). A worker that dies
  mid-run is retried on another worker by the scheduler; after 2 deaths the scheduler gives
  the task up (``distributed.scheduler.allowed-failures = 1``) and the run becomes a
  ``failed`` row. A worker holds only the run it executes
  (``distributed.scheduler.worker-saturation = 1.0``), so that a death counts against that run
  alone. Both are set for the local cluster; start a cluster's scheduler with
  ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1`` and
  ``DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION=1.0`` for the same rule.
- **Worker exit.** Every FMU carries the project's own FMI library (``fmu_support/native``),
  which never finalizes the host's Python, so a worker process that ran FMUs exits normally
  with status 0; the tests check it on ``dask worker`` processes.
"""
from __future__ import annotations

import atexit
import contextlib
import dataclasses
import hashlib
import inspect
import logging
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from ..config import RunSpec
from ..cosim import RunResult, instance_class
from ..errors import ConfigError
from ..results.metrics import METRIC_NAMES, metrics_of

STATUSES = ("ok", "diverged", "failed")


@dataclasses.dataclass(frozen=True)
class PlannedRun:
    """One run of a study, compare or tune: its spec, its sample number and the values it varies (row columns)."""

    spec: RunSpec
    sample: int = 0
    varied: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def run_id(self) -> str:
        return self.spec.run_id


def base_row(planned: PlannedRun) -> dict[str, Any]:
    """The columns of a run's row that name it: run_id, controller, scenario and the values it varies."""
    return {"run_id": planned.run_id, "controller": planned.spec.controller, "scenario": planned.spec.scenario,
            **planned.varied}


def failed_row(planned: PlannedRun, message: str, wall_s: float | None = None) -> dict[str, Any]:
    """The row of a run that gave no result: status ``failed``, ``message`` on one line, no metric."""
    return {**base_row(planned), "status": "failed", "message": message, "wall_s": wall_s,
            **dict.fromkeys(METRIC_NAMES)}


def result_row(planned: PlannedRun, result: RunResult) -> dict[str, Any]:
    """The row of a finished run: its status, message, wall time and metrics (None for a run of < 2 rows)."""
    metrics = metrics_of(result) if len(result.data) >= 2 else dict.fromkeys(METRIC_NAMES)
    return {**base_row(planned), "status": result.status, "message": result.message, "wall_s": result.wall_time,
            **metrics}


# ------------------------------------------------------------------ worker side
_WORKER_FMUS: dict[str, Path] = {}  # sha256 -> the FMU file in this worker process's folder
_WORKER_DIR: list[Path] = []
_WORKER_INSTANCES: dict[tuple[str, str], Any] = {}  # (sha256, instance name) -> the instance kept across runs


def _worker_fmu(sha: str, blob: bytes) -> Path:
    """The path of the FMU with this sha256 in this process, written (and checked) on first use."""
    path = _WORKER_FMUS.get(sha)
    if path is not None:
        return path
    if hashlib.sha256(blob).hexdigest() != sha:
        raise RuntimeError(f"FMU bytes do not match their sha256 {sha[:12]}: not using them")
    if not _WORKER_DIR:
        _WORKER_DIR.append(Path(tempfile.mkdtemp(prefix="cable-cosim-fmus-")))
        atexit.register(shutil.rmtree, _WORKER_DIR[0], True)
    path = _WORKER_DIR[0] / f"{sha}.fmu"
    path.write_bytes(blob)
    _WORKER_FMUS[sha] = path
    return path


def _worker_instance(sha: str, blob: bytes, name: str, fmi_version: int) -> Any:
    """The FMU instance (of FMI ``fmi_version``) this worker keeps for (sha256, name); ``run`` resets and
    initializes it."""
    inst = _WORKER_INSTANCES.get((sha, name))
    if inst is None:
        inst = _WORKER_INSTANCES[(sha, name)] = instance_class(fmi_version)(_worker_fmu(sha, blob), name)
    return inst


def _drop_instances(*keys: tuple[str, str]) -> None:
    for key in keys:
        inst = _WORKER_INSTANCES.pop(key, None)
        if inst is not None:
            inst.close()


def execute_run(planned: PlannedRun, plant: tuple[str, bytes], controller: tuple[str, bytes],
                keep_series: bool) -> dict[str, Any]:
    """One run in a worker: ``{"row", "result" (the RunResult if keep_series), "timing"}``; never raises."""
    from ..cosim import run

    t0 = time.perf_counter()
    keys = ((plant[0], "plant"), (controller[0], "controller"))
    try:
        version = planned.spec.fmi_version
        instances = (_worker_instance(*plant, "plant", version), _worker_instance(*controller, "controller", version))
        result = run(planned.spec, instances=instances, progress=False)
        if result.status != "ok":  # an FMU after an error, or a diverged plant: fresh instances next time
            _drop_instances(*keys)
        return {"row": result_row(planned, result), "result": result if keep_series else None,
                "timing": result.timing}
    except Exception as exc:  # a failed run is a row, never a dead task
        _drop_instances(*keys)
        return {"row": failed_row(planned, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0),
                "result": None, "timing": {}}


# ------------------------------------------------------------------ client side
@contextlib.contextmanager
def open_client(client: Any = None, scheduler: str | None = None, workers: int | None = None,
                log: Callable[[str], None] | None = None,
                dashboard: bool = True) -> Iterator[tuple[Any, dict[str, Any]]]:
    """The Dask client to use and a description of its cluster: the given one, a scheduler's, or a LocalCluster
    (with the dashboard on a free port if ``dashboard``)."""
    import dask
    from dask.distributed import Client, LocalCluster

    if client is not None:
        yield client, _describe(client, "client given by the caller")
        return
    if scheduler:
        with Client(scheduler) as c:
            yield c, _describe(c, f"scheduler {scheduler}")
        return
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers = {workers!r} is not allowed: must be an integer >= 1")
    n = workers or os.cpu_count() or 1
    with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                          "distributed.scheduler.worker-saturation": 1.0}):
        # silence_logs: the workers' warnings (such as those of the tasks cancelled when a command stops) stay off
        # the command's stderr, whose failures are one line; a run's own failure is its row
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, silence_logs=logging.ERROR,
                               dashboard_address=":0" if dashboard else None)
    try:
        with Client(cluster) as c:
            info = _describe(c, f"LocalCluster, {n} worker process(es)", dashboard)
            if log:
                log(f"Dask {info['kind']}; dashboard: {info['dashboard']}")
            yield c, info
    finally:
        cluster.close()


def _describe(client: Any, kind: str, dashboard: bool = True) -> dict[str, Any]:
    link = "off"
    if dashboard:
        try:
            import bokeh  # noqa: F401  the dashboard needs it
            link = client.dashboard_link
        except ImportError:
            link = "not served (pip install bokeh)"
    workers = client.scheduler_info(n_workers=-1)["workers"] if _takes_n_workers(client) \
        else client.scheduler_info()["workers"]
    return {"kind": kind, "scheduler": client.scheduler.address, "dashboard": link,
            "workers": len(workers), "threads": sum(w.get("nthreads", 1) for w in workers.values())}


def _takes_n_workers(client: Any) -> bool:
    return "n_workers" in inspect.signature(client.scheduler_info).parameters


def fmu_payloads(fmu_dir: str | Path, names: Iterable[str]) -> dict[str, tuple[str, bytes]]:
    """{model identifier: (sha256, bytes)} of the FMU files the runs need."""
    out = {}
    for name in sorted(names):
        blob = (Path(fmu_dir) / f"{name}.fmu").read_bytes()
        out[name] = (hashlib.sha256(blob).hexdigest(), blob)
    return out


def _payload(p: tuple[str, bytes]) -> tuple[str, bytes]:
    return p


class RunTasks:
    """Planned runs submitted as tasks on ``client``, with the FMU files they need shipped once each.

    The files are those of ``fmu_dir`` for a run of FMI 2.0 and of its subfolder ``fmi3`` for a run of
    FMI 3.0 (:func:`master.builder.layout.fmu_folder`), by the run's ``RunSpec.fmi_version``.

    ``submit`` returns the task's future; ``outcome`` turns a finished one into
    ``{"row", "result", "timing"}``, a task the scheduler gave up (its worker died twice) or that
    raised into a failed row.
    """

    def __init__(self, client: Any, fmu_dir: str | Path, keep_series: bool) -> None:
        self.client, self.fmu_dir, self.keep_series = client, Path(fmu_dir), keep_series
        self._payloads: dict[tuple[int, str], Any] = {}

    def _payload(self, name: str, fmi_version: int) -> Any:
        """The task that holds the FMU file ``name`` of FMI ``fmi_version``: a task rather than scattered data,
        so that the scheduler can compute it again when every worker that held it has died."""
        from ..builder.layout import fmu_folder

        if (fmi_version, name) not in self._payloads:
            (sha, blob), = fmu_payloads(fmu_folder(self.fmu_dir, fmi_version), {name}).values()
            self._payloads[(fmi_version, name)] = self.client.submit(_payload, (sha, blob),
                                                                     key=f"fmu-{name}-{sha[:16]}")
        return self._payloads[(fmi_version, name)]

    def submit(self, planned: PlannedRun, priority: int = 0) -> Any:
        version = planned.spec.fmi_version
        return self.client.submit(execute_run, planned, self._payload("CablePlant", version),
                                  self._payload(planned.spec.controller_spec.fmu, version), self.keep_series,
                                  key=f"run-{planned.run_id}-{uuid.uuid4().hex[:8]}", priority=priority)

    @staticmethod
    def outcome(future: Any, planned: PlannedRun) -> dict[str, Any]:
        try:
            return future.result()
        except Exception as exc:
            what = "its worker died twice" if type(exc).__name__ == "KilledWorker" else type(exc).__name__
            return {"row": failed_row(planned, f"the task failed ({what}): {exc}"), "result": None, "timing": {}}


def execute(runs: Iterable[PlannedRun], client: Any, fmu_dir: str | Path, keep_series: bool,
            on_done: Callable[[PlannedRun, dict[str, Any]], None]) -> None:
    """Run every planned run as a task on ``client``, started in the order given, with the FMUs of ``fmu_dir``
    (:class:`RunTasks`); ``on_done(planned, outcome)`` as each finishes (:meth:`RunTasks.outcome`)."""
    from dask.distributed import as_completed

    runs = list(runs)
    if not runs:
        return
    tasks = RunTasks(client, fmu_dir, keep_series)
    futures = {tasks.submit(planned, priority=-i): planned for i, planned in enumerate(runs)}
    try:
        for fut in as_completed(futures):
            planned = futures.pop(fut)
            on_done(planned, tasks.outcome(fut, planned))
    finally:
        client.cancel(list(futures), force=True)
