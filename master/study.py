"""``cable-cosim study``: parameter sweeps and Monte Carlo studies on Dask (``dask.distributed``).

A study file (:mod:`master.study_file`) expands into runs; each run is one Dask task,
:func:`execute_run`, which runs the co-simulation in the worker and returns a row: the run's
id, controller, scenario, varied values, status, message, wall time and the metrics of
:mod:`master.metrics` per joint (``rms_e_steady[1]``, ...). Python API::

    from dask.distributed import Client
    from master.study import run_study
    df = run_study("studies/robustness.toml", client=Client("tcp://head:8786"), out="results/rob")

Without a client, a ``LocalCluster`` (one single-threaded worker process per core) runs the study;
``scheduler=`` connects to an existing cluster instead.

- **The FMUs travel with the tasks.** The client submits the bytes of each FMU file with its
  sha256 once, as a task every run depends on (so the scheduler recomputes it when every
  worker that held it has died); a worker fetches it once, checks the hash and keeps the file
  in a per-process folder (:data:`_WORKER_FMUS`), so a worker needs only the installed
  package, not the build or the source tree. It instantiates each FMU once and reuses the
  instance for every run (``run(instances=...)``: fmi2Reset, then the run's start values),
  which costs far less than a fresh instance (``python -m benchmarks.study_throughput``
  prints both); after a run that did not end ok the instances are freed and the next run
  gets fresh ones.
- **Failures are rows.** A run that fails or diverges returns its status and message; an
  exception in the task becomes a ``failed`` row. A worker that dies mid-run is retried on
  another worker by the scheduler; after 2 deaths the scheduler gives the task up
  (``distributed.scheduler.allowed-failures = 1``) and the run becomes a ``failed`` row. A
  worker holds only the run it executes (``distributed.scheduler.worker-saturation = 1.0``),
  so that a death counts against that run alone. Both are set for the local cluster; start a
  cluster's scheduler with ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1`` and
  ``DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION=1.0`` for the same rule.
- **Worker exit.** Every FMU carries the project's own FMI library (``fmu_support/native``),
  which never finalizes the host's Python, so a worker process that ran FMUs exits normally
  with status 0; the tests check it on ``dask worker`` processes.
- **Results** (``out``): ``runs.csv`` gets one line per finished run, appended and flushed at
  once; ``study.json`` (the study file, versions, cluster, timing) is rewritten atomically;
  ``SUMMARY.md`` and the figures come from :mod:`master.study_report` at the end. With
  ``save_series = true`` each run also writes ``series/<run_id>/<scenario>_<controller>.csv``
  and ``.json``, the files of ``cable-cosim run``, written by the client.
- **Resume.** ``resume=True`` keeps the complete lines of ``runs.csv`` (a line cut short by a
  kill is dropped) and submits only the runs whose ``run_id`` is not among them.
"""
from __future__ import annotations

import atexit
import contextlib
import csv
import hashlib
import io
import json
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from fmu_support.paramspec import flat_dict

from .controllers import CONTROLLERS
from .cosim import RunConfig, RunResult
from .metrics import METRIC_COLUMNS, run_metrics
from .options import HelpFormatter
from .results import atomic_write, run_table, strict_json, tracking_metrics, versions, write_run
from .study_file import Study, StudyError, load_study

STATUSES = ("ok", "diverged", "failed")
METRIC_NAMES = tuple(f"{m}[{i}]" for m in METRIC_COLUMNS for i in (1, 2))

# ------------------------------------------------------------------ worker side
_WORKER_FMUS: dict[str, Path] = {}  # sha256 -> the FMU file in this worker process's folder
_WORKER_DIR: list[Path] = []
_WORKER_INSTANCES: dict[tuple[str, str], Any] = {}  # (sha256, instance name) -> FmuInstance kept across runs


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


def _worker_instance(sha: str, blob: bytes, name: str):
    """The FMU instance this worker keeps for (sha256, name); ``run`` resets and initializes it."""
    from .fmi import FmuInstance

    inst = _WORKER_INSTANCES.get((sha, name))
    if inst is None:
        inst = _WORKER_INSTANCES[(sha, name)] = FmuInstance(_worker_fmu(sha, blob), name)
    return inst


def _drop_instances(*keys: tuple[str, str]) -> None:
    for key in keys:
        inst = _WORKER_INSTANCES.pop(key, None)
        if inst is not None:
            inst.close()


def run_config(spec: dict[str, Any], fmu_dir: str = "fmus") -> RunConfig:
    """The RunConfig of a run spec (one entry of ``Study.runs()``)."""
    return RunConfig(controller=spec["controller"], scenario=spec["scenario"], stop_time=spec["stop_time"],
                     step=spec["step"], tde_delay_steps=spec["tde_delay_steps"], coupling=spec["coupling"],
                     overrides=dict(spec["overrides"]), fmu_dir=fmu_dir, divergence_limit=spec["divergence_limit"],
                     progress=False)


def metrics_row(result: RunResult) -> dict[str, Any]:
    """The metrics of :func:`master.metrics.run_metrics` as ``name[joint]`` columns (None where undefined)."""
    if len(result.data) < 2:
        return dict.fromkeys(METRIC_NAMES)
    per_joint = run_metrics(run_table(result), flat_dict(result.resolved.controller))
    return {f"{m}[{i}]": per_joint[i].get(m) for m in METRIC_COLUMNS for i in (1, 2)}


def execute_run(spec: dict[str, Any], plant: tuple[str, bytes], controller: tuple[str, bytes], fmu_dir: str,
                keep_series: bool) -> dict[str, Any]:
    """One run in a worker: ``{"row", "result" (the RunResult if keep_series), "timing"}``; never raises."""
    from .cosim import run

    t0 = time.perf_counter()
    base = {"run_id": spec["run_id"], "controller": spec["controller"], "scenario": spec["scenario"],
            **spec.get("varied", {})}
    keys = ((plant[0], "plant"), (controller[0], "controller"))
    try:
        instances = (_worker_instance(*plant, "plant"), _worker_instance(*controller, "controller"))
        result = run(run_config(spec, fmu_dir), instances=instances)
        if result.status != "ok":  # an FMU after an error, or a diverged plant: fresh instances next time
            _drop_instances(*keys)
        row = {**base, "status": result.status, "message": result.message, "wall_s": result.wall_time,
               **metrics_row(result)}
        return {"row": row, "result": result if keep_series else None, "timing": result.timing}
    except Exception as exc:  # a failed run is a row, never a dead task
        _drop_instances(*keys)
        row = {**base, "status": "failed", "message": f"{type(exc).__name__}: {exc}",
               "wall_s": time.perf_counter() - t0, **dict.fromkeys(METRIC_NAMES)}
        return {"row": row, "result": None, "timing": {}}


# ------------------------------------------------------------------ client side
@contextlib.contextmanager
def open_client(client=None, scheduler: str | None = None, workers: int | None = None,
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
    n = workers or os.cpu_count() or 1
    with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                          "distributed.scheduler.worker-saturation": 1.0}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0" if dashboard else None)
    try:
        with Client(cluster) as c:
            info = _describe(c, f"LocalCluster, {n} worker process(es)", dashboard)
            if log:
                log(f"Dask {info['kind']}; dashboard: {info['dashboard']}")
            yield c, info
    finally:
        cluster.close()


def _describe(client, kind: str, dashboard: bool = True) -> dict[str, Any]:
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


def _takes_n_workers(client) -> bool:
    import inspect
    return "n_workers" in inspect.signature(client.scheduler_info).parameters


def fmu_payloads(fmu_dir: str | Path, names: set[str]) -> dict[str, tuple[str, bytes]]:
    """{model identifier: (sha256, bytes)} of the FMU files the runs need."""
    out = {}
    for name in sorted(names):
        blob = (Path(fmu_dir) / f"{name}.fmu").read_bytes()
        out[name] = (hashlib.sha256(blob).hexdigest(), blob)
    return out


def _payload(p: tuple[str, bytes]) -> tuple[str, bytes]:
    return p


def execute(specs: list[dict[str, Any]], client, fmu_dir: str | Path, keep_series: bool,
            on_done: Callable[[dict[str, Any], dict[str, Any]], None]) -> None:
    """Run every spec as a task on ``client``; ``on_done(spec, outcome)`` as each finishes.

    A task the scheduler gives up (its worker died twice) or that raised becomes a failed row.
    """
    from dask.distributed import as_completed

    if not specs:
        return
    names = {"CablePlant"} | {CONTROLLERS[s["controller"]].fmu for s in specs}
    # a task rather than scattered data: the scheduler can recompute a task's result that died with its workers
    payloads = {name: client.submit(_payload, p, key=f"fmu-{name}-{p[0][:16]}")
                for name, p in fmu_payloads(fmu_dir, names).items()}
    futures = {}
    for i, spec in enumerate(specs):  # the runs start in the order of specs (priorities 0, -1, ...)
        fut = client.submit(execute_run, spec, payloads["CablePlant"], payloads[CONTROLLERS[spec["controller"]].fmu],
                            str(fmu_dir), keep_series, key=f"run-{spec['run_id']}-{uuid.uuid4().hex[:8]}",
                            priority=-i)
        futures[fut] = spec
    ac = as_completed(futures)
    try:
        for fut in ac:
            spec = futures.pop(fut)
            try:
                outcome = fut.result()
            except Exception as exc:
                what = "its worker died twice" if type(exc).__name__ == "KilledWorker" else type(exc).__name__
                outcome = {"row": {"run_id": spec["run_id"], "controller": spec["controller"],
                                   "scenario": spec["scenario"], **spec.get("varied", {}), "status": "failed",
                                   "message": f"the task failed ({what}): {exc}", "wall_s": None,
                                   **dict.fromkeys(METRIC_NAMES)}, "result": None, "timing": {}}
            on_done(spec, outcome)
    finally:
        client.cancel(list(futures), force=True)


class RunsCsv:
    """``runs.csv``: a header, then one line per run appended and flushed as the run finishes.

    On resume, the complete lines are kept and a last line cut short (no newline) is cut off.
    """

    def __init__(self, path: Path, columns: list[str], resume: bool) -> None:
        self.path = path
        self.columns = columns
        self.done: set[str] = set()
        header = self._line(columns)
        text = path.read_text() if path.exists() else ""
        complete = text[: text.rfind("\n") + 1]
        if complete and complete.split("\n", 1)[0] + "\n" != header:
            raise StudyError(f"{path} was written by a study with other columns: choose another --out folder")
        if complete != header and complete and not resume:
            raise StudyError(f"{path} already holds runs: pass --resume to continue the study, or choose another "
                             "--out folder")
        with open(path, "a+", newline="") as f:
            f.truncate(len(complete.encode()))
            if not complete:
                f.write(header)
        records = list(csv.reader(io.StringIO(complete)))[1:]
        for record in records:
            self.done.add(record[0])
        self.kept = len(records)
        self._f = open(path, "a", newline="")

    @staticmethod
    def _line(values: list[Any]) -> str:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        return buf.getvalue()

    def append(self, row: dict[str, Any]) -> None:
        values = []
        for c in self.columns:
            v = row.get(c)
            if isinstance(v, str):
                v = " | ".join(v.splitlines())
            values.append("" if v is None else repr(v) if isinstance(v, float) else v)
        self._f.write(self._line(values))
        self._f.flush()
        os.fsync(self._f.fileno())
        self.done.add(row["run_id"])

    def close(self) -> None:
        self._f.close()

    def runs_added(self) -> int:
        """The lines appended since the file was opened, counted in the file (so an interrupt cannot skew it)."""
        with open(self.path, newline="") as f:
            return sum(1 for _ in csv.reader(f)) - 1 - self.kept


def columns_of(study: Study) -> list[str]:
    return ["run_id", "controller", "scenario", *study.varied, "status", "message", "wall_s", *METRIC_NAMES]


class _Progress:
    """Runs done, failed, ETA: tqdm if it is installed, else a line on stderr every few seconds."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.done, self.failed = total, enabled, 0, 0
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        if enabled:
            try:
                from tqdm import tqdm
                self.bar = tqdm(total=total, unit="run", file=sys.stderr, smoothing=0.05)
            except ImportError:
                pass

    def update(self, status: str) -> None:
        self.done += 1
        self.failed += status != "ok"
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(f"failed/diverged {self.failed}", refresh=False)
            self.bar.update(1)
            return
        now = time.perf_counter()
        if now - self.last > 5.0 or self.done == self.total:
            self.last = now
            eta = (now - self.t0) / self.done * (self.total - self.done)
            print(f"  {self.done}/{self.total} runs, {self.failed} failed/diverged, eta {eta:.0f} s", file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_study(study: Study | str | Path, client=None, out: str | Path | None = None, resume: bool = False,
              scheduler: str | None = None, workers: int | None = None, fmu_dir: str | None = None,
              progress: bool = False, log: Callable[[str], None] | None = None):
    """Run a study; return its runs as a pandas DataFrame (one row per run, the columns of ``runs.csv``).

    ``study`` is a path to a study file or a loaded :class:`~master.study_file.Study`. ``client``:
    a ``dask.distributed.Client`` to run on (else ``scheduler``'s address, else a LocalCluster of
    ``workers`` processes). ``out``: the results folder (``runs.csv``, ``study.json``,
    ``SUMMARY.md``, figures); None keeps the rows in memory only. ``resume``: skip the runs
    already in ``out/runs.csv``. Raises StudyError for an invalid study, before any run.
    """
    import pandas as pd

    from .build import build_all
    from .results import read_csv
    from .study_report import write_report

    if not isinstance(study, Study):
        study = load_study(study, fmu_dir)
    elif fmu_dir:
        study.fmu_dir = fmu_dir
    if study.save_series:
        from .output import csv_writer

        csv_writer()  # the runs' CSVs can be written: told before any run
    specs = study.runs()
    columns = columns_of(study)
    out_dir = Path(out) if out is not None else None
    rows: list[dict[str, Any]] = []
    table: RunsCsv | None = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        table = RunsCsv(out_dir / "runs.csv", columns, resume)
    todo = [s for s in specs if table is None or s["run_id"] not in table.done]
    build_all(study.fmu_dir, names={"CablePlant"} | {CONTROLLERS[c].fmu for c in study.controllers},
              log=log)
    meta: dict[str, Any] = {"study_file": study.path, "study": study.text, "runs": len(specs),
                            "runs_submitted": len(todo), "resumed": len(specs) - len(todo), "versions": versions(),
                            "fmus": {n: sha for n, (sha, _) in fmu_payloads(
                                study.fmu_dir, {"CablePlant"} | {CONTROLLERS[c].fmu for c in study.controllers}
                            ).items()}, "status": "running"}

    def write_meta():
        if out_dir is not None:
            atomic_write(out_dir / "study.json",
                         lambda f: json.dump(strict_json(meta), f, indent=2, default=str, allow_nan=False))

    t0 = time.perf_counter()
    bar = _Progress(len(todo), progress)
    loop_s = []

    def on_done(spec, outcome):
        row = outcome["row"]
        if table is not None:
            table.append(row)
        rows.append(row)
        if "loop_s" in outcome["timing"]:
            loop_s.append(outcome["timing"]["loop_s"])
        if outcome["result"] is not None and out_dir is not None:
            result = outcome["result"]
            write_run(result, out_dir / "series" / spec["run_id"], plot=False, metrics=tracking_metrics(result))
        bar.update(row["status"])

    try:
        with open_client(client, scheduler, workers, log) as (c, info):
            meta["cluster"] = info
            write_meta()
            if log:
                log(f"{len(specs)} runs, {len(specs) - len(todo)} already in runs.csv, {len(todo)} to run")
            execute(todo, c, study.fmu_dir, study.save_series, on_done)
        meta["status"] = "finished"
    except KeyboardInterrupt:
        meta["status"] = "interrupted"
        raise
    finally:
        bar.close()
        wall = time.perf_counter() - t0
        if table is not None:
            table.close()
        done = len(rows) if table is None else table.runs_added()
        meta["timing"] = {"wall_s": wall, "runs_done": done,
                          "runs_per_minute": 60.0 * done / wall if wall > 0 else None, "loop_s_sum": sum(loop_s)}
        write_meta()
    if out_dir is None:
        df = pd.DataFrame(rows, columns=columns)
    else:
        df = read_csv(out_dir / "runs.csv")
        write_report(df, study, out_dir)
    return df


# ------------------------------------------------------------------ command line
def cmd_study(args) -> int:
    def log(message: str) -> None:
        print(message, file=sys.stderr)

    try:
        df = run_study(args.study, out=args.out, resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                       fmu_dir=args.fmu_dir, progress=True, log=log)
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are in {Path(args.out) / 'runs.csv'}; --resume continues the study",
              file=sys.stderr)
        return 130
    bad = df[df["status"] != "ok"]
    print(f"study {args.study}: {len(df)} runs in {args.out} ({len(bad)} failed or diverged)")
    print(f"  runs    {Path(args.out) / 'runs.csv'}")
    print(f"  summary {Path(args.out) / 'SUMMARY.md'}")
    return 0


def add_study_command(subparsers) -> None:
    """Register ``cable-cosim study STUDY.toml --out DIR [--scheduler ADDR] [--workers N] [--resume]``."""
    s = subparsers.add_parser("study", formatter_class=HelpFormatter,
                              help="run a parameter sweep or Monte Carlo study (TOML) on Dask")
    s.add_argument("study", help="study file (TOML; see studies/ and master.study_file)")
    s.add_argument("--out", default="results/study", help="results folder (runs.csv, study.json, SUMMARY.md)")
    s.add_argument("--scheduler", default=None, help="address of a Dask scheduler, e.g. tcp://head:8786 "
                                                     "(default: a local cluster)")
    s.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    s.add_argument("--resume", action="store_true", help="skip the runs already in --out/runs.csv")
    s.add_argument("--fmu-dir", default=None, help="folder of the FMUs (default: the study's fmu_dir or fmus)")
    s.set_defaults(func=cmd_study)
