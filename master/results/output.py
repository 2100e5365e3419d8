"""The output process of ``cable-cosim run``: the CSV written, and the run figure drawn, beside the loop.

:class:`OutputProcess` is a child process forked before the run; the loop hands it the rows
chunk by chunk (:class:`master.results.files.CsvSink`), it formats them into the CSV
(:func:`master.results.csv_file.format_rows`) and keeps the figure's columns in bounded memory
(:class:`FigureRows`), and after the loop it draws the run figure, which it has laid out
meanwhile (:class:`master.results.figures.TrackingFigure`). This module imports only numpy, so
that the command line can fork the process before its other imports.
"""
from __future__ import annotations

import dataclasses
import queue
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DependencyError
from .csv_file import csv_writer
from .data_file import DataWriter
from .selection import RowPlan

_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class OutputProcess:
    """A child process that writes a run's CSV as its rows come and then draws the run figure from them.

    Forked (multiprocessing's "fork") before the run starts, it has what the parent has imported and
    no FMU. The loop sends it each chunk of rows through a pipe (:class:`CsvSink` with ``output``);
    the child formats and writes them beside the loop (:class:`master.results.data_file.DataWriter`: the rows
    and columns of the run's output selection, as CSV or Parquet) and keeps the figure's columns
    (:class:`FigureRows`). With ``figure`` it imports matplotlib at once, in a thread; told the
    figure to expect (:meth:`expect_figure`), it lays it out meanwhile
    (:class:`master.results.figures.TrackingFigure`), so that after the loop only the data are put in and drawn
    (:meth:`draw`, then :meth:`wait_drawn`); a run that ends otherwise gets a figure made anew. It ignores SIGINT and
    SIGTERM (the parent decides how the run ends and writes its results) and ends when the parent
    closes the pipe (:meth:`close`) or dies. An error in the child is raised in the parent by the
    call that waits for it (:meth:`close_csv`, :meth:`wait_drawn`).
    """

    def __init__(self, figure: bool = True) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        jobs_out, self._jobs = ctx.Pipe(duplex=False)
        self._replies, replies_in = ctx.Pipe(duplex=False)
        try:  # room for a few chunks of rows, so that the loop does not wait while the child is busy
            import fcntl
            fcntl.fcntl(self._jobs.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
        except OSError:
            pass
        sys.stdout.flush()
        sys.stderr.flush()
        self._proc = ctx.Process(target=_output_child, args=(jobs_out, replies_in, (self._jobs, self._replies), figure),
                                 name="cable-cosim-output", daemon=True)
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)  # until the child ignores them
        try:
            self._proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        jobs_out.close()
        replies_in.close()

    def __enter__(self) -> OutputProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def expect_figure(self, layout: tuple[float, str] | None) -> None:
        """The run figure to lay out ahead: ``(t_end [s], title)`` of the run as planned, or None for no figure."""
        self._send(("layout", layout))

    def open_csv(self, path: Path, columns: list[str], planned_rows: int, plan: RowPlan | None = None,
                 units: dict[str, str | None] | None = None) -> None:
        """Open the data file (CSV or Parquet, the rows and columns of ``plan``, default all) and write its header;
        an error of the child's (no pyarrow, a bad path) is raised here."""
        self._send(("open", str(path), columns, planned_rows, plan, units))
        self._reply()

    def write_rows(self, chunk: np.ndarray) -> None:
        self._send(("rows", np.ascontiguousarray(chunk, dtype=np.float64).tobytes()))

    def close_csv(self) -> None:
        """Wait until the CSV is written and closed."""
        self._send(("close",))
        self._reply()

    def draw(self, path: Path, title: str) -> None:
        """Start drawing the run figure titled ``title`` into the PNG ``path``."""
        self._send(("draw", str(path), title))

    def wait_drawn(self) -> float:
        """Wait for the figure of :meth:`draw`; return the child's drawing time [s]."""
        return self._reply()

    def close(self) -> None:
        """End the child: close the pipe, which it takes as the end; kill it if it has not ended after 10 s."""
        self._jobs.close()
        self._replies.close()
        self._proc.join(10.0)
        if self._proc.exitcode is None:
            self._proc.kill()
            self._proc.join()

    def _send(self, message: tuple) -> None:
        try:
            self._jobs.send(message)
        except (OSError, EOFError):
            raise self._ended() from None

    def _reply(self) -> Any:
        try:
            kind, value = self._replies.recv()
        except (OSError, EOFError):
            raise self._ended() from None
        except Exception as exc:  # an error that does not unpickle
            raise RuntimeError(f"the process writing the CSV and the figure failed: {exc}") from None
        if kind == "error":
            raise value
        return value

    def _ended(self) -> OSError:
        self._proc.join(1.0)
        return OSError(f"the process writing the CSV and the figure (pid {self._proc.pid}) ended early "
                       f"(exit code {self._proc.exitcode})")


def _output_child(jobs: Any, replies: Any, parent_ends: tuple[Any, Any], figure: bool) -> None:
    """The child of :class:`OutputProcess`: "layout", "open", "rows"..., "close", "draw", until the pipe closes.

    "open", "close" and "draw" are answered. After an error it skips the rows and sends the error in the
    next answer; the CSV writer is imported at once, so that its absence is told at "open", before the loop.
    """
    for conn in parent_ends:  # the parent's ends: closed here, so that the parent's exit ends the pipe
        conn.close()
    for sig in _STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    draft = _FigureDraft() if figure else None
    writer: DataWriter | None = None
    rows: FigureRows | None = None
    width = 0
    error: BaseException | None = None
    try:
        csv_writer()
    except DependencyError as exc:
        error = exc
    while True:
        try:
            message = jobs.recv()
        except (OSError, EOFError):
            return
        kind, value = message[0], None
        if error is None:
            try:
                if kind == "layout":
                    layout = message[1]
                    if layout is not None and draft is None:
                        draft = _FigureDraft()
                    if draft is not None:
                        draft.layout.put(layout)
                    if layout is None:  # no figure: the draft ends once matplotlib is imported
                        draft = None
                elif kind == "open":
                    _, path, columns, planned_rows, plan, units = message
                    width = len(columns)
                    rows = FigureRows(columns, planned_rows) if draft is not None else None
                    writer = DataWriter(path, columns, plan, units)
                elif kind == "rows":
                    chunk = np.frombuffer(message[1], dtype=np.float64).reshape(-1, width)
                    assert writer is not None
                    writer.write(chunk)
                    if rows is not None:
                        rows.add(chunk)
                elif kind == "close":
                    assert writer is not None
                    writer.close()
                elif kind == "draw":
                    _, path, title = message
                    t0 = time.perf_counter()
                    if rows is None:
                        raise RuntimeError("the output process was told to expect no figure")
                    _draw(rows.table(), Path(path), title, draft)
                    draft = None
                    value = time.perf_counter() - t0
            except Exception as exc:
                error = exc
                if writer is not None:  # the file is given up: its space is freed when the parent removes it
                    writer.abort()
        if kind in ("open", "close", "draw"):
            reply = ("error", error) if error is not None else ("ok", value)
            try:
                replies.send(reply)
            except (OSError, EOFError):
                return
            except Exception:  # an error that does not pickle
                try:
                    replies.send(("error", RuntimeError(f"{type(error).__name__}: {error}")))
                except Exception:
                    return


class _FigureDraft(threading.Thread):
    """In the output process: imports matplotlib at once and, given the run's ``(t_end, title)`` on
    :attr:`layout` (None: no figure), makes the :class:`master.results.figures.TrackingFigure`."""

    def __init__(self) -> None:
        super().__init__(name="figure-draft", daemon=True)
        self.layout: queue.SimpleQueue = queue.SimpleQueue()
        self.figure: Any = None
        self.start()

    def run(self) -> None:
        try:
            from . import figures

            figures.import_matplotlib()
            layout = self.layout.get()
            if layout is not None:
                self.figure = figures.TrackingFigure(*layout)
        except Exception:
            pass  # the figure is then made anew, and that raises what is wrong


def _draw(table: Columns, path: Path, title: str, draft: _FigureDraft | None) -> None:
    """Write the run figure of ``table`` into the PNG ``path``: into the draft's figure if it fits, else anew."""
    from . import figures

    fig = None
    if draft is not None:
        draft.layout.put(None)  # if the layout never came
        draft.join()
        fig = draft.figure
    if fig is not None and fig.fits(float(table.column("time")[-1]), title):
        figures.save(fig.fill(table, title), path)
    else:
        figures.plot_tracking_error(table, path, title)


#: the columns the run figure draws, and how many rows of them it keeps at most
FIGURE_COLUMNS = ("time", "reference.qd[1]", "reference.qd[2]", "plant.q[1]", "plant.q[2]",
                  "controller.tau[1]", "controller.tau[2]")
FIGURE_ROWS = 40_000


@dataclasses.dataclass
class Columns:
    """A table of named columns: what the run figure draws from."""

    columns: list[str]
    data: np.ndarray

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]


class FigureRows:
    """The run figure's columns of a run's rows, given chunk by chunk (any sizes), in bounded memory.

    Up to ``max_rows`` rows are kept whole. A longer run is cut into equal buckets of rows from its
    first row, sized for ``planned_rows`` rows; each bucket keeps its first row and the rows where a
    drawn series (qd, q, tau per joint) has its minimum or maximum, so every peak of the series
    survives and the memory does not grow with the run's length. A bucket with a non-finite value
    (a diverged run's end) is kept whole.
    """

    def __init__(self, columns: list[str], planned_rows: int, max_rows: int = FIGURE_ROWS) -> None:
        self._index = [columns.index(c) for c in FIGURE_COLUMNS]
        self._max_rows = max_rows
        per_bucket = 1 + 2 * (len(FIGURE_COLUMNS) - 1)
        self._bucket = max(1, -(-planned_rows * per_bucket // max_rows))  # rows per bucket, rounded up
        self._whole: list[np.ndarray] | None = []  # the rows so far, while they are <= max_rows
        self._rows = 0
        self._kept: list[np.ndarray] = []
        self._pending = np.empty((0, len(FIGURE_COLUMNS)))  # the rows of the bucket not yet complete

    def add(self, chunk: np.ndarray) -> None:
        part = chunk[:, self._index]
        self._rows += len(part)
        if self._whole is not None:
            self._whole.append(part)
            if self._rows <= self._max_rows:
                return
            part, self._whole = np.concatenate(self._whole), None
        values = np.concatenate([self._pending, part])
        full = len(values) // self._bucket * self._bucket
        self._kept += [self._extremes(values[k:k + self._bucket]) for k in range(0, full, self._bucket)]
        self._pending = values[full:]

    @staticmethod
    def _extremes(part: np.ndarray) -> np.ndarray:
        series = part[:, 1:]
        if not np.isfinite(series).all():
            return part
        return part[sorted({0, *series.argmin(axis=0).tolist(), *series.argmax(axis=0).tolist()})]

    def table(self) -> Columns:
        if self._whole is not None:
            parts = self._whole
        else:
            parts = self._kept + ([self._extremes(self._pending)] if len(self._pending) else [])
        data = np.concatenate(parts) if parts else np.empty((0, len(FIGURE_COLUMNS)))
        return Columns(list(FIGURE_COLUMNS), data)


