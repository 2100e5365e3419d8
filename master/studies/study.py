"""``cable-cosim study``: parameter sweeps and Monte Carlo studies on Dask (``dask.distributed``).

A study file (:mod:`master.studies.spec`) expands into planned runs; the Dask engine
(:mod:`master.studies.engine`) runs each as a task and returns its row. Python API::

    from dask.distributed import Client
    from master import run_study
    df = run_study("studies/robustness.toml", client=Client("tcp://head:8786"), out="results/rob")

Without a client, a ``LocalCluster`` (one single-threaded worker process per core) runs the study;
``scheduler=`` connects to an existing cluster instead.

- **Results** (``out``): ``runs.csv`` gets one line per finished run, appended and flushed at
  once; ``study.json`` (the study file, versions, cluster, timing) is rewritten atomically;
  ``SUMMARY.md`` and the figures come from :mod:`master.studies.report` at the end. With
  ``save_series = true`` each run also writes ``series/<run_id>/<stem>.csv`` (or ``.parquet``)
  and ``.json``, the files of ``cable-cosim run`` (the rows, columns and format of the study's
  ``output_interval``, ``variables`` and ``format``), written by the client.
- **Resume.** ``resume=True`` keeps the complete lines of ``runs.csv`` (a line cut short by a
  kill is dropped) and submits only the runs whose ``run_id`` is not among them.
"""
from __future__ import annotations

import csv
import io
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..results.files import atomic_write, strict_json, versions, write_run
from ..results.metrics import METRIC_NAMES, metrics_of
from ..results.space import Need, check_space, is_no_space, no_space
from ..results.units import column_units, missing_signal_fmus, table_units, write_units
from .engine import PlannedRun, execute, fmu_payloads, open_client
from .spec import Study, StudyError, load_study


class RunsCsv:
    """``runs.csv``: a header, then one line per run appended and flushed as the run finishes.

    On resume, the complete lines are kept and a last line cut short (no newline) is cut off; with ``fresh``
    none are (a study's :func:`claim_folder` decides which before). ``done`` holds the first column of every
    line (a study's run_id). ``kind`` names the command in errors.
    """

    def __init__(self, path: Path, columns: list[str], resume: bool, kind: str = "study",
                 fresh: bool = False) -> None:
        self.path = path
        self.columns = columns
        self.done: set[str] = set()
        header = self._line(columns)
        complete = "" if fresh else held_lines(path)
        if complete and complete.split("\n", 1)[0] + "\n" != header:
            raise StudyError(f"{path} was written by a {kind} with other columns: choose another --out folder")
        if complete != header and complete and not resume:
            raise StudyError(f"{path} already holds runs: pass --resume to continue the {kind}, or choose another "
                             "--out folder")
        with open(path, "a+", newline="") as f:
            f.truncate(len(complete.encode()))
            if not complete:
                f.write(header)
        records = list(csv.reader(io.StringIO(complete)))[1:]
        self.done.update(record[0] for record in records)
        self.kept = len(records)
        self._f = open(path, "a", newline="")

    @staticmethod
    def _line(values: list[Any]) -> str:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        return buf.getvalue()

    @classmethod
    def line_of(cls, row: dict[str, Any], columns: list[str]) -> str:
        """A row as a line: each float as its repr (it reads back to the same double), None as nothing, a message
        on one line."""
        values = []
        for c in columns:
            v = row.get(c)
            if isinstance(v, str):
                v = " | ".join(v.splitlines())
            values.append("" if v is None else repr(float(v)) if isinstance(v, float) else v)
        return cls._line(values)

    def append(self, row: dict[str, Any]) -> None:
        line = self.line_of(row, self.columns)
        self._f.write(line)
        self._f.flush()
        os.fsync(self._f.fileno())
        self.done.add(str(next(csv.reader([line]))[0]))

    def close(self) -> None:
        self._f.close()

    def runs_added(self) -> int:
        """The lines appended since the file was opened, counted in the file (so an interrupt cannot skew it)."""
        with open(self.path, newline="") as f:
            return sum(1 for _ in csv.reader(f)) - 1 - self.kept


def held_lines(path: Path) -> str:
    """The complete lines of a ``runs.csv`` (header included), or "" if there is none."""
    text = path.read_text() if path.exists() else ""
    return text[: text.rfind("\n") + 1]


#: the files a study writes into its folder (besides ``series/`` and the figures ``steady_rms_*.png``)
STUDY_FILES = ("runs.csv", "runs.units.json", "study.json", "SUMMARY.md")


def claim_folder(out_dir: Path, study: Study, columns: list[str], resume: bool, force: bool) -> bool:
    """Whether the study starts afresh in ``out_dir``; StudyError for a folder it must not write in.

    The folder holds this study's results when every run in its ``runs.csv`` is one this study plans
    (a study whose Monte Carlo samples were raised still holds them); those are continued with
    ``resume``. Another study's results (other columns, or runs this study does not plan) are
    refused, and so are this study's without ``resume``; ``force`` removes either (the files of
    :data:`STUDY_FILES`, the figures and ``series/``) and starts afresh.
    """
    complete = held_lines(out_dir / "runs.csv")
    records = list(csv.reader(io.StringIO(complete)))
    if len(records) <= 1 and (not records or records[0] == columns):
        return False  # nothing held (a header only): nothing to continue
    planned = {p.run_id for p in study.runs()}
    other = [r[0] for r in records[1:] if r and r[0] not in planned]
    if force:
        for name in STUDY_FILES:
            (out_dir / name).unlink(missing_ok=True)
        for png in out_dir.glob("steady_rms_*.png"):
            png.unlink()
        shutil.rmtree(out_dir / "series", ignore_errors=True)
        return True
    where = f"--out {out_dir}"
    if records[0] != columns or other:
        try:
            name = json.loads((out_dir / "study.json").read_text()).get("study_file") or "another study file"
        except (OSError, ValueError, AttributeError):
            name = "another study file"
        what = "other columns" if records[0] != columns else f"{len(other)} run(s) that {study.path} does not plan"
        raise StudyError(f"{where} holds the results of another study ({name}: {what}): choose another --out "
                         "folder, or pass --force to replace them")
    if not resume:
        raise StudyError(f"{where} already holds runs: pass --resume to continue the study ({len(records) - 1} of "
                         f"its {len(planned)} runs are done), --force to start it again, or choose another --out "
                         "folder")
    return False


SERIES_SIDECAR_BYTES = 20_000  # a saved run's JSON sidecar, at most
RUNS_CSV_LINE_BYTES = 1_000  # a line of runs.csv, at most


def series_need(todo: list[PlannedRun], study: Study) -> Need:
    """The space the runs ``todo`` need in the study's folder: their lines of runs.csv and, with save_series,
    their data files and sidecars."""
    from ..cosim import columns

    lines = RUNS_CSV_LINE_BYTES * len(todo) + 100_000  # and study.json, SUMMARY.md, the figures
    if not study.save_series or not todo:
        return Need(0, 0, study.output.format, extra=lines)
    needs = []
    for p in todo:
        plan = study.output.plan(columns(p.spec), p.spec.step, strict=False)
        needs.append(Need(plan.rows_written(p.spec.n_steps() + 1), len(plan.columns(columns(p.spec))),
                          study.output.format, extra=SERIES_SIDECAR_BYTES))
    return Need.total(needs, extra=lines)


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


def run_study(study: Study | str | Path, client: Any = None, out: str | Path | None = None, resume: bool = False,
              scheduler: str | None = None, workers: int | None = None, fmu_dir: str | None = None,
              progress: bool = False, log: Callable[[str], None] | None = None, force: bool = False,
              fmi_version: int | None = None) -> Any:
    """Run a study; return its runs as a pandas DataFrame (one row per run, the columns of ``runs.csv``).

    ``study`` is a path to a study file or a loaded :class:`~master.studies.spec.Study`. ``client``:
    a ``dask.distributed.Client`` to run on (else ``scheduler``'s address, else a LocalCluster of
    ``workers`` processes). ``out``: the results folder (``runs.csv``, ``study.json``,
    ``SUMMARY.md``, figures); None keeps the rows in memory only. ``resume``: skip the runs
    already in ``out/runs.csv`` (with none left, no cluster is started); ``force``: replace the results
    ``out`` holds, this study's or another's (:func:`claim_folder`). ``fmu_dir`` and ``fmi_version`` replace the
    study file's ``fmu_dir`` and ``fmi`` (a study file's runs with the FMI 3.0 FMUs are other runs, with other
    run ids, than its runs with the FMI 2.0 ones). Raises StudyError for an invalid study, or a folder that holds
    results it may not continue or replace, before any run.
    """
    import pandas as pd

    from ..builder.fmus import build_all
    from ..builder.layout import fmu_folder
    from ..config import check_fmi_version
    from ..registry import get_controller
    from ..results.csv_file import csv_writer, read_csv
    from .report import write_report

    if fmi_version is not None:
        check_fmi_version(fmi_version)
    if not isinstance(study, Study):
        study = load_study(study, fmu_dir, fmi_version)
    else:
        if fmu_dir:
            study.fmu_dir = fmu_dir
        if fmi_version is not None:
            study = study.with_fmi_version(fmi_version)
    if study.save_series:
        csv_writer()  # the runs' CSVs can be written: told before any run
    planned = study.runs()
    columns = columns_of(study)
    out_dir = Path(out) if out is not None else None
    rows: list[dict[str, Any]] = []
    table: RunsCsv | None = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        fresh = claim_folder(out_dir, study, columns, resume, force)
        held = set() if fresh else {r[0] for r in list(csv.reader(io.StringIO(held_lines(out_dir / "runs.csv"))))[1:]}
        need = series_need([p for p in planned if p.run_id not in held], study)
        check_space(out_dir, need, "nothing was run")
        table = RunsCsv(out_dir / "runs.csv", columns, resume=True, fresh=fresh)  # claim_folder refused the rest
    todo = [p for p in planned if table is None or p.run_id not in table.done]
    need = series_need(todo, study)
    fmus = ["CablePlant", *dict.fromkeys(get_controller(c).fmu for c in study.controllers)]
    folder = fmu_folder(study.fmu_dir, study.fmi_version)  # the FMUs of the study's FMI version
    build_all(folder, names=[*fmus, *(missing_signal_fmus(folder) if study.save_series else [])], log=log,
              fmi_version=study.fmi_version)
    if out_dir is not None:
        write_units(out_dir / "runs.csv", table_units(columns, study.controllers, study.scenarios))
    meta: dict[str, Any] = {"study_file": study.path, "study": study.text, "runs": len(planned),
                            "runs_submitted": len(todo), "resumed": len(planned) - len(todo),
                            "fmi_version": study.fmi_version, "versions": versions(),
                            "fmus": {n: sha for n, (sha, _) in fmu_payloads(folder, fmus).items()},
                            "status": "running"}

    def write_meta() -> None:
        if out_dir is not None:
            atomic_write(out_dir / "study.json",
                         lambda f: json.dump(strict_json(meta), f, indent=2, default=str, allow_nan=False))

    t0 = time.perf_counter()
    bar = _Progress(len(todo), progress)
    loop_s = []

    def on_done(run: PlannedRun, outcome: dict[str, Any]) -> None:
        row = outcome["row"]
        if table is not None:
            table.append(row)
        rows.append(row)
        if "loop_s" in outcome["timing"]:
            loop_s.append(outcome["timing"]["loop_s"])
        if outcome["result"] is not None and out_dir is not None:
            result = outcome["result"]
            write_run(result, out_dir / "series" / run.run_id, plot=False, metrics=metrics_of(result),
                      units=column_units(result.columns, folder, run.spec), selection=study.output)
        bar.update(row["status"])

    try:
        if log:
            log(f"{len(planned)} runs, {len(planned) - len(todo)} already in runs.csv, {len(todo)} to run")
        if todo:
            with open_client(client, scheduler, workers, log) as (c, info):
                meta["cluster"] = info
                write_meta()
                execute(todo, c, study.fmu_dir, study.save_series, on_done)
        meta["status"] = "finished"
    except KeyboardInterrupt:
        meta["status"] = "interrupted"
        raise
    except OSError as exc:
        if out_dir is not None and is_no_space(exc):  # runs.csv keeps each run's line whole, as it is appended
            meta["status"] = "no space left on device"
            raise no_space(out_dir, need, f"the {len(rows)} run(s) done are in runs.csv (--resume continues the "
                                          "study once there is room)") from None
        raise
    finally:
        bar.close()
        wall = time.perf_counter() - t0
        if table is not None:
            table.close()
        done = len(rows) if table is None else table.runs_added()
        meta["timing"] = {"wall_s": wall, "runs_done": done,
                          "runs_per_minute": 60.0 * done / wall if wall > 0 else None, "loop_s_sum": sum(loop_s)}
        try:
            write_meta()
        except OSError as exc:
            if not is_no_space(exc):
                raise
    if out_dir is None:
        df = pd.DataFrame(rows, columns=columns)
    else:
        df = read_csv(out_dir / "runs.csv")
        write_report(df, study, out_dir)
    return df
