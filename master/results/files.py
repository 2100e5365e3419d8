"""Results of a run: CSV, configuration sidecar, summary metrics, figures.

CSV: first column ``time``, then ``component.variable`` columns, one row per
communication point including t = 0, each float written as the shortest
decimal that reads back to it bit for bit (:func:`master.results.csv_file.format_rows`).

``cable-cosim run`` streams the rows into ``<out>/.cable-cosim-tmp/<pid>/``
(:class:`RunDir`) as the run proceeds (:class:`CsvSink`), through a child
process that formats them beside the loop and then draws the figure
(:class:`master.results.output.OutputProcess`), and renames the finished files into ``<out>``, so
a reader never sees a half written file. A
run that did not end "ok" writes its completed rows under
``<stem>_<status>`` (``_interrupted``, ``_failed``, ``_diverged``) and never
replaces a complete result; every run removes the stale files of its own name
set. Files get the mode ``0o666 & ~umask``.
"""
from __future__ import annotations

import functools
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RunSpec, run_id
from ..cosim import CHUNK_ROWS, RunResult
from ..errors import ConfigError
from .csv_file import csv_header, format_rows
from .data_file import DataWriter, data_columns, read_table, write_table
from .figures import plot_tracking_error, run_title
from .metrics import RunningMetrics, metrics_of
from .output import FIGURE_COLUMNS, FIGURE_ROWS, Columns, FigureRows, OutputProcess
from .selection import OutputSelection, RowPlan


def file_mode() -> int:
    """The mode of a new file under the process's umask: 0o666 & ~umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: Path, write: Callable[[Any], Any], binary: bool = False) -> None:
    """Write ``path`` through ``write(f)`` into a temporary file beside it, then rename it into place.

    ``f`` is a text file, or with ``binary`` a bytes file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as f:
            write(f)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def writing(data: str | bytes) -> Callable[[Any], Any]:
    """A ``write`` for :func:`atomic_write` that writes ``data`` (text, or bytes with ``binary``)."""
    return lambda f: f.write(data)


def run_table(result: Any) -> dict[str, np.ndarray]:
    """A run's recorded table as its CSV holds it (every float exactly): column name -> values (views of
    ``result.data``), the mapping :mod:`master.results.metrics` and the comparison figures read."""
    return {name: result.data[:, j] for j, name in enumerate(result.columns)}


def write_csv(path: Path, columns: list[str], data: np.ndarray) -> None:
    """Write a results CSV atomically: the header, then the rows chunk by chunk (:func:`format_rows`)."""
    def w(f: Any) -> None:
        f.write(csv_header(columns))
        for k0 in range(0, len(data), CHUNK_ROWS):
            f.write(format_rows(data[k0:k0 + CHUNK_ROWS]))
    atomic_write(path, w)


def write_data(path: Path, columns: list[str], data: np.ndarray, plan: RowPlan | None = None,
               units: Mapping[str, str | None] | None = None) -> int:
    """Write a run's data file (CSV, or Parquet for such a ``plan``) of ``data``, the rows and columns of ``plan``
    (default: all, :func:`write_csv`); return the rows written."""
    if plan is None or plan.full:
        write_csv(path, columns, data)
        return len(data)
    return write_table(path, columns, data, plan, units, CHUNK_ROWS)


TMP_DIR = ".cable-cosim-tmp"


class RunDir:
    """The private folder ``<out>/.cable-cosim-tmp/<pid>`` of one run, locked (flock) while the run lives.

    Entering it removes the folders of other runs that are not locked and whose
    process is gone (or, if its id was reused, that are older than a minute);
    leaving it removes the folder.
    """

    def __init__(self, out_dir: Path | str) -> None:
        self.root = Path(out_dir) / TMP_DIR
        self.path = self.root / str(os.getpid())
        self._lock: int | None = None

    def __enter__(self) -> RunDir:
        import fcntl
        shutil.rmtree(self.path, ignore_errors=True)
        self.path.mkdir(parents=True)
        self._lock = os.open(self.path / "lock", os.O_CREAT | os.O_WRONLY, 0o600)
        fcntl.flock(self._lock, fcntl.LOCK_EX)
        for other in self.root.iterdir():
            if other != self.path and _stale(other):
                shutil.rmtree(other, ignore_errors=True)
        return self

    def __exit__(self, *exc: object) -> None:
        shutil.rmtree(self.path, ignore_errors=True)
        if self._lock is not None:
            os.close(self._lock)
        try:
            self.root.rmdir()
        except OSError:
            pass  # another run's folder is still there


def _stale(folder: Path) -> bool:
    """Whether the RunDir ``folder`` belongs to no live run: its lock is free and its process gone or it is old."""
    import fcntl

    from ..fmi import pid_alive
    try:
        fd = os.open(folder / "lock", os.O_RDONLY)
    except OSError:
        fd = None
    if fd is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False  # a live run holds it
        finally:
            os.close(fd)
    if not folder.name.isdigit() or not pid_alive(int(folder.name)):
        return True
    try:
        return time.time() - folder.stat().st_mtime > 60.0
    except OSError:
        return False


class CsvSink:
    """A :class:`master.cosim.Sink` that writes the rows to a data file as they come and computes the run's metrics.

    The file holds the rows and columns of ``plan`` (:class:`master.results.selection.RowPlan`; default all, as
    CSV) with the columns' ``units`` (Parquet keeps them); the metrics are those of every row given. With
    ``output`` (a :class:`master.results.output.OutputProcess`) the rows go to that process, which writes
    them and keeps the run figure's columns of the run's ``planned_rows`` rows; the loop then only copies
    each chunk into a pipe. ``close`` returns once the file is complete and keeps its duration in
    ``close_s`` [s]. ``metrics()`` gives every metric of the rows given
    (:class:`master.results.metrics.RunningMetrics`; ``controller_params`` gives M_bar).
    """

    def __init__(self, path: Path | str, output: OutputProcess | None = None, planned_rows: int = 0,
                 controller_params: Mapping[str, Any] | None = None, plan: RowPlan | None = None,
                 units: Mapping[str, str | None] | None = None) -> None:
        self.path = Path(path)
        self._writer: DataWriter | None = None
        self._output = output
        self._planned_rows = planned_rows
        self._params = dict(controller_params or {})
        self._metrics: RunningMetrics | None = None
        self._plan = plan
        self._units = dict(units) if units is not None else None
        self.rows = 0
        self.close_s = 0.0

    def open(self, columns: list[str]) -> None:
        self._metrics = RunningMetrics(columns, self._params)
        if self._output is not None:
            self._output.open_csv(self.path, columns, self._planned_rows, self._plan, self._units)
        else:
            self._writer = DataWriter(self.path, columns, self._plan, self._units)

    def write(self, chunk: np.ndarray) -> None:
        if self._output is not None:
            self._output.write_rows(chunk)
        else:
            assert self._writer is not None
            self._writer.write(chunk)
        self.rows += len(chunk)
        assert self._metrics is not None
        self._metrics.add(chunk)

    def close(self, status: str) -> None:
        t0 = time.perf_counter()
        if self._output is not None:
            self._output.close_csv()
        elif self._writer is not None:
            self._writer.close()
        self.close_s = time.perf_counter() - t0

    @property
    def rows_written(self) -> int:
        """The rows in the data file: those of the plan of the rows given."""
        return (self._plan or RowPlan()).rows_written(self.rows)

    def metrics(self) -> dict[str, Any]:
        return self._metrics.values() if self._metrics is not None and self.rows else {}


def figure_table(result: RunResult, path: Path, max_rows: int = FIGURE_ROWS) -> Columns:
    """The run figure's columns of ``result``, read back from its data file ``path`` (:class:`FigureRows`)."""
    columns = list(FIGURE_COLUMNS)
    rows = FigureRows(columns, result.n_rows, max_rows)
    table = read_table(path, columns)
    for k0 in range(0, len(table), max_rows):
        rows.add(table.iloc[k0:k0 + max_rows].to_numpy())
    return rows.table()


@functools.lru_cache(maxsize=1)
def _versions() -> tuple[tuple[str, str], ...]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("cable-cosim", "fmpy", "pythonfmu", "pythonfmu3", "numpy", "pandas", "pyarrow"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return tuple(out.items())


def versions() -> dict[str, str]:
    """Python, the platform and the versions of the packages a run's results depend on (read once per process)."""
    return dict(_versions())


def sidecar(result: RunResult, data_name: str, metrics: dict[str, Any], units: Mapping[str, str | None] | None = None,
            selection: OutputSelection | None = None, rows: int | None = None) -> dict[str, Any]:
    """The JSON sidecar of a run: status, configuration, parameter values, versions, timing, ``metrics``, the
    ``units`` of the data file's columns (:func:`master.results.units.column_units`) and its ``output``
    selection (:class:`master.results.selection.OutputSelection`).

    ``divergence``: for a diverged run, when, which variable, its value and limit, and the state then
    (:class:`master.coupling.Divergence`); ``fmu_log``: the failing FMU's last messages in full. The data
    file is named under its format (``"csv": "STEM.csv"`` or ``"parquet": "STEM.parquet"``) and holds
    ``rows`` rows (default: every completed row); ``time_reached_s`` is the time of the run's last completed
    row; ``config.overrides`` holds the --set values.
    """
    spec = result.spec
    sim_time = result.sim_time
    selection = selection or OutputSelection()
    return {
        "status": result.status,
        "message": result.message,
        "fmu_log": result.fmu_log,
        "divergence": getattr(result, "divergence", None),
        selection.format: data_name,
        "rows": int(result.n_rows if rows is None else rows),
        "time_reached_s": sim_time,
        "config": spec.to_dict(),
        "run_id": spec.run_id,
        "controller_fmu": f"{spec.controller_spec.fmu}.fmu",
        "parameters": spec.parameters(),
        "versions": versions(),
        "timing": {**result.timing, "simulated_s": sim_time,
                   "real_time_factor": sim_time / result.wall_time if result.wall_time > 0 else None},
        "metrics": metrics,
        "units": None if units is None else dict(units),
        "output": selection.to_dict(),
    }


def strict_json(obj: Any) -> Any:
    """Replace non-finite floats (NaN, inf from a diverged run) by None, recursively."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj


ENDINGS = ("interrupted", "failed", "diverged")  # a run that did not end "ok" writes <stem>_<status>.*


def run_stem(spec: RunSpec, selection: OutputSelection | None = None) -> str:
    """``<scenario>_<controller>``, with ``_<8 hex digits>`` when any setting differs from the defaults: the run
    id's (stop time, step, coupling, L, divergence limit, --set), or with an output selection (interval,
    variables, format) the hash of both. Two configurations never share a stem."""
    stem = f"{spec.scenario}_{spec.controller}"
    selection = selection or OutputSelection()
    if selection.is_default:
        return stem if spec.is_default else f"{stem}_{spec.run_id[:8]}"
    return f"{stem}_{run_id({'run': spec.to_dict(), 'output': selection.to_dict()})[:8]}"


def name_set(out_dir: Path, name: str) -> dict[str, Path]:
    """The files of one result name: the data file (CSV or Parquet), the sidecar and the figure."""
    return {"csv": out_dir / f"{name}.csv", "parquet": out_dir / f"{name}.parquet", "json": out_dir / f"{name}.json",
            "png": out_dir / f"{name}_tracking_error.png"}


def write_run(result: RunResult, out_dir: Path | str, plot: bool = True, metrics: dict[str, Any] | None = None, *,
              stem: str | None = None, streamed: Path | None = None, work: Path | None = None,
              output: OutputProcess | None = None, units: Mapping[str, str | None] | None = None,
              selection: OutputSelection | None = None) -> dict[str, Path]:
    """Write the data file, the sidecar JSON and (if possible) the tracking-error plot; returns the paths by kind
    (``csv`` or ``parquet``, ``json``, ``png``).

    The files are ``<stem>.*`` for an "ok" run, else ``<stem>_<status>.*`` (``stem`` defaults to
    :func:`run_stem`). The data file holds the rows, columns and format of ``selection`` (default: every
    row and column, CSV); ``streamed``: that file already written into ``work`` as the run went
    (:class:`CsvSink` with the selection's plan), then ``metrics`` must be given; otherwise it is written
    from ``result.data``. ``output``: the :class:`master.results.output.OutputProcess` that wrote it; it
    draws the figure from the rows it kept while the sidecar is put together. ``metrics`` default to
    :func:`master.results.metrics.metrics_of` (every row, whatever the selection keeps); ``units``: the
    columns' units (:func:`master.results.units.column_units`). The sidecar's timing gets ``figure_s``, how
    long the figure took after the loop [s] (and ``figure_draw_s``, the drawing in the output process).
    Files are made in ``work`` (default: a :class:`RunDir` of ``out_dir``) and renamed into ``out_dir``; the
    stale files of the name set are removed, and an "ok" run also removes its stem's partial results.
    """
    out_dir = Path(out_dir)
    if work is None:
        with RunDir(out_dir) as rd:
            return write_run(result, out_dir, plot, metrics, stem=stem, streamed=streamed, work=rd.path,
                             output=output, units=units, selection=selection)
    selection = selection or OutputSelection()
    plan = selection.plan(result.columns, result.spec.step, strict=False)
    kept = plan.columns(result.columns)
    kept_units = None if units is None else {c: units.get(c) for c in kept}
    stem = stem or run_stem(result.spec, selection)
    name = stem if result.ok else f"{stem}_{result.status}"
    made = name_set(Path(work), name)
    for kind in SUFFIX_KINDS:
        if kind != selection.format:
            del made[kind]
    data_path = made[selection.format]
    if streamed is None:
        rows = write_data(data_path, result.columns, result.data, plan, kept_units)
        if metrics is None:
            metrics = metrics_of(result)
    else:
        os.replace(streamed, data_path)
        rows = plan.rows_written(result.n_rows)
    assert metrics is not None
    drawn = plot and result.n_rows > 1
    t0 = time.perf_counter()
    if drawn and output is not None:
        output.draw(made["png"], run_title(result))
    meta = sidecar(result, data_path.name, metrics, kept_units, selection, rows)
    if drawn:
        if output is not None:
            meta["timing"]["figure_draw_s"] = output.wait_drawn()
        else:
            table = result if streamed is None else figure_table(result, data_path)
            plot_tracking_error(table, made["png"], run_title(result))
        meta["timing"]["figure_s"] = time.perf_counter() - t0
    else:
        del made["png"]
    with open(made["json"], "w") as f:
        json.dump(strict_json(meta), f, indent=2, default=str, allow_nan=False)
    mode = file_mode()
    final = name_set(out_dir, name)
    for kind, path in made.items():
        os.chmod(path, mode)
        os.replace(path, final[kind])
    stale = [p for kind, p in final.items() if kind not in made]
    if result.ok:
        stale += [p for ending in ENDINGS for p in name_set(out_dir, f"{stem}_{ending}").values()]
    for path in stale:
        path.unlink(missing_ok=True)
    return {kind: final[kind] for kind in made}


SUFFIX_KINDS = ("csv", "parquet")  # the kinds of a run's data file in name_set


def read_result(path: Path | str, columns: Sequence[str] | None = None) -> tuple[Any, dict[str, Any]]:
    """A run's results: its table (a pandas DataFrame, every float exactly as written) and its sidecar.

    ``path`` is the run's data file or its sidecar (``STEM.csv``, ``STEM.parquet`` or ``STEM.json``); the
    other file is found beside it by the sidecar's ``csv`` (or ``parquet``) entry. ``columns``: only
    those (a ConfigError names the first the file does not hold).
    """
    path = Path(path)
    sidecar_path = path if path.suffix == ".json" else path.with_suffix(".json")
    try:
        meta = json.loads(sidecar_path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no sidecar {sidecar_path.name} beside it (it holds the run's configuration)") \
            from None
    except ValueError as exc:
        raise ConfigError(f"{sidecar_path} is not a run's sidecar: not JSON ({exc})") from None
    if not isinstance(meta, dict) or not ("csv" in meta or "parquet" in meta) or "config" not in meta:
        raise ConfigError(f"{sidecar_path} is not a run's sidecar: it names no data file or configuration")
    data = sidecar_path.with_name(data_name(meta))
    if columns is not None:
        held = data_columns(data)
        missing = [c for c in columns if c not in held]
        if missing:
            output = meta.get("output") or {}
            kept = f" (written with --variables {' '.join(output['variables'])})" if output.get("variables") else ""
            raise ConfigError(f"{data.name} has no column {missing[0]}{kept}: this needs {', '.join(columns)}")
    return read_table(data, columns), meta


def run_title_of(meta: Mapping[str, Any]) -> str:
    """The run figure's title of a run from its sidecar (as :func:`master.results.figures.run_title` makes it)."""
    from .figures import config_title

    return config_title(RunSpec(**meta["config"]), meta["status"], float(meta["time_reached_s"]))


def data_name(meta: Mapping[str, Any]) -> str:
    """The file name of a run's data file, from its sidecar."""
    return meta.get("csv") or meta["parquet"]
