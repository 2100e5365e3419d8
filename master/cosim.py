"""The co-simulation master: plant FMU + controller FMU + reference + TDE buffer.

``run`` executes one :class:`master.config.RunSpec` and records every signal at the
communication points t_k = k h in the order of :func:`columns`. The couplings
(Gauss-Seidel, Jacobi, dependency order) and their timing are described in
:mod:`master.coupling`.
"""
from __future__ import annotations

import dataclasses
import mmap
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from signal_fmu.reference import REFERENCE_OUTPUTS
from signal_fmu.tde_buffer import TdeBuffer

from .config import RunSpec

if TYPE_CHECKING:
    from .fmi import FmuBase

PLANT_OUTPUTS = tuple(f"{b}[{i}]" for b in ("q", "dq", "ddq", "theta", "dtheta", "tau_j") for i in (1, 2))
TDE_OUTPUTS = ("tau_delayed[1]", "tau_delayed[2]", "ddq_delayed[1]", "ddq_delayed[2]")


def columns(spec: RunSpec) -> list[str]:
    """The recorded columns of a run, in CSV order: ``time``, the reference's, the plant's, the TDE buffer's and
    the controller's outputs, each ``component.variable``."""
    return (["time"] + [f"reference.{c}" for c in REFERENCE_OUTPUTS] + [f"plant.{c}" for c in PLANT_OUTPUTS]
            + [f"tde.{c}" for c in TDE_OUTPUTS] + [f"controller.{c}" for c in spec.controller_spec.law.output_names()])


@dataclasses.dataclass
class RunResult:
    """The recorded table of one run (row k at t_k) and how the run ended.

    ``data`` holds every completed row, or, for a run given a ``sink``, the
    last chunk written to it; ``n_rows`` counts the completed rows either way.
    """

    spec: RunSpec
    columns: list[str]
    data: np.ndarray  # rows completed (with a sink: the last chunk), all columns
    status: str  # "ok" | "failed" | "diverged" | "interrupted"
    message: str
    wall_time: float
    timing: dict[str, float]
    n_rows: int = -1  # -1: len(data)
    fmu_log: str = ""  # the failing FMU's last log messages, tracebacks included
    divergence: dict[str, Any] | None = None  # a diverged run: when, what, the limit and the state (Divergence)

    def __post_init__(self) -> None:
        if self.n_rows < 0:
            self.n_rows = len(self.data)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def sim_time(self) -> float:
        """The time of the last completed row [s] (0 if none)."""
        return float(self.data[-1, 0]) if len(self.data) else 0.0

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]


class StopRequest:
    """A request to stop a run at the next step boundary; ``set`` may be called from a signal handler or thread.

    ``run`` accepts this or a ``threading.Event``: anything with ``is_set()``.
    """

    __slots__ = ("_set",)

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set


class Sink(Protocol):
    """Where ``run`` streams the completed rows: ``open``, then ``write`` per chunk, then ``close``."""

    def open(self, columns: list[str]) -> None: ...

    def write(self, chunk: np.ndarray) -> None: ...  # float64, shape (m, len(columns))

    def close(self, status: str) -> None: ...


CHUNK_ROWS = 1000  # rows per chunk streamed to a sink, and per progress update
# reserve no swap for the rows not yet reached (Linux MAP_NORESERVE, which older mmap modules do not name)
_NORESERVE = getattr(mmap, "MAP_NORESERVE", 0x4000 if sys.platform.startswith("linux") else 0)


class _Table:
    """The result table of n + 1 rows that ClosedLoop fills, prepared chunk by chunk.

    Without a sink it is an ordinary array. With a sink it is an anonymous
    memory map reserved for all rows: a chunk's pages are released once the
    chunk is written, so the resident memory stays that of a few chunks.
    """

    def __init__(self, n_rows: int, columns: list[str], reference: Any, h: float, streamed: bool) -> None:
        self.ncol, self.reference, self.h = len(columns), reference, h
        if streamed:
            self._map: mmap.mmap | None = mmap.mmap(-1, max(n_rows * self.ncol * 8, 1),
                                                    flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | _NORESERVE)
            self.data = np.frombuffer(self._map, dtype=np.float64, count=n_rows * self.ncol).reshape(n_rows, self.ncol)
            self._released = 0  # bytes of the map released so far (page aligned)
        else:
            self._map = None
            self.data = np.full((n_rows, self.ncol), np.nan)
            t = np.arange(n_rows, dtype=float) * h
            self.data[:, 0] = t
            self.data[:, 1:7] = reference.evaluate(t)

    def prepare(self, k0: int, k1: int) -> None:
        """Rows k0 .. k1 - 1 before they are stepped: time and reference set, every other value NaN."""
        if self._map is None:
            return
        t = np.arange(k0, k1, dtype=float) * self.h
        rows = self.data[k0:k1]
        rows[:, 7:] = np.nan
        rows[:, 0] = t
        rows[:, 1:7] = self.reference.evaluate(t)

    def release(self, k1: int) -> None:
        """Give back the memory of the rows before k1 (already written to the sink, never read again)."""
        if self._map is None:
            return
        end = k1 * self.ncol * 8 // mmap.PAGESIZE * mmap.PAGESIZE
        if end > self._released:
            self._map.madvise(mmap.MADV_DONTNEED, self._released, end - self._released)
            self._released = end


def _progress_bar(total: int, enabled: bool | None) -> Any:
    """A tqdm bar on stderr over the steps; ``enabled`` None: when stderr is a terminal, once the run has taken 2 s."""
    from tqdm import tqdm
    show = sys.stderr.isatty() if enabled is None else enabled
    return tqdm(total=total, disable=not show, delay=2.0 if enabled is None else 0.0, unit="step",
                unit_scale=True, file=sys.stderr, dynamic_ncols=True, mininterval=0.5)


def run(spec: RunSpec, fmu_dir: Path | str = "fmus", *, fmu_paths: dict[str, Path] | None = None,
        instances: tuple[Any, Any] | None = None, sink: Sink | None = None, stop: StopRequest | Any | None = None,
        progress: bool | None = None) -> RunResult:
    """Run one co-simulation; never raises for FMU errors or divergence (see RunResult.status).

    The FMUs are ``fmu_paths`` (model identifier -> path, as :func:`master.builder.fmus.build_all`
    returns them, checked), or those of ``fmu_dir`` (for ``spec.fmi_version`` 3 its subfolder ``fmi3``), checked
    here (:func:`master.builder.stamp.verify_fmu`; a missing or corrupt FMU fails the run). ``instances``: an
    instantiated ``(plant, controller)`` pair of :class:`master.fmi.FmuInstance` (FMI 3.0:
    :class:`master.fmi3.FmuInstance3`), reset and initialized here and left to the caller (not freed); by default
    the FMUs are instantiated and freed here.
    ``sink``: receives the completed rows in chunks of ``CHUNK_ROWS`` as the run
    proceeds, then ``close(status)``; ``RunResult.data`` then holds only the
    last chunk, and ``timing`` gets ``sink_s``, the time spent in ``write``
    (part of ``loop_s``). ``stop``: checked once per step (between FMU calls); when set,
    the run ends with status "interrupted" after the rows completed so far. ``progress``: a bar on
    stderr (None: when stderr is a terminal, once the run has taken 2 s).
    """
    from .coupling import STEPS, ClosedLoop, Divergence, plant_divergence
    from .fmi import FmuError

    fmu = spec.controller_spec.fmu
    h = spec.step
    n = spec.n_steps()
    names = columns(spec)
    table = _Table(n + 1, names, spec.reference, h, streamed=sink is not None)
    data = table.data
    step = STEPS[spec.coupling]
    stopped = (stop if stop is not None else StopRequest()).is_set

    status, message, fmu_log = "ok", "", ""
    divergence: dict[str, Any] | None = None
    k = k_done = -1
    written = last = 0  # rows given to the sink; the first row of the last chunk
    timing = {}
    plant = ctrl = None
    bar = _progress_bar(n, progress)
    wall0 = time.perf_counter()
    try:
        if sink is not None:
            sink.open(names)
        if instances is None:
            if fmu_paths is None:
                from .builder.layout import fmu_folder
                from .builder.stamp import verify_fmu

                folder = fmu_folder(fmu_dir, spec.fmi_version)
                fmu_paths = {name: folder / f"{name}.fmu" for name in ("CablePlant", fmu)}
                for path in fmu_paths.values():
                    if (problem := verify_fmu(path)) is not None:
                        raise FmuError(problem)
            instance = instance_class(spec.fmi_version)
            plant = instance(fmu_paths["CablePlant"], "plant")
            ctrl = instance(fmu_paths[fmu], "controller")
        else:
            plant, ctrl = instances
            plant.reset()
            ctrl.reset()
        start = spec.start_values()
        plant.initialize(0.0, spec.stop_time, start["plant"])
        ctrl.initialize(0.0, spec.stop_time, start["controller"])
        loop = ClosedLoop(plant, ctrl, TdeBuffer(spec.tde_delay_steps, h), data, names, h, spec.divergence_limit)
        timing["setup_s"] = time.perf_counter() - wall0
        loop0 = time.perf_counter()
        for k0 in range(0, n + 1, CHUNK_ROWS):
            k1 = min(k0 + CHUNK_ROWS, n + 1)
            table.prepare(k0, k1)
            for k in range(k0, k1):
                step(loop, k)
                if stopped():
                    raise _Stopped
            if sink is not None:
                w0 = time.perf_counter()
                sink.write(data[k0:k1])
                timing["sink_s"] = timing.get("sink_s", 0.0) + time.perf_counter() - w0
                table.release(k0)  # the rows before this chunk; this chunk is kept as the last one
                last, written = k0, k1
            bar.set_postfix_str(f"t = {(k1 - 1) * h:.3f} s", refresh=False)
            bar.update(min(k1, n) - bar.n)
        timing["loop_s"] = time.perf_counter() - loop0
        k_done = n
    except _Stopped:
        status, message, k_done = "interrupted", f"stopped at t = {k * h:.6g} s (step {k} of {n})", k
    except Divergence as exc:
        status, message, k_done, divergence = "diverged", str(exc), k, exc.details
    except FmuError as exc:
        fmu_log = exc.log
        if "PlantDiverged" in exc.reason:  # the plant FMU refuses a step whose state runs away: the run diverged
            diverged = plant_divergence(exc.reason, k * h)
            status, message, divergence = "diverged", str(diverged), diverged.details
        else:
            status = "failed"
            message = f"at t = {k * h:.6g} s (step {k}): {exc}" if k >= 0 else str(exc)
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted by the user" + (f" at t = {k * h:.6g} s" if k >= 0 else "")
    finally:
        bar.close()
        if instances is None:
            for inst in (ctrl, plant):
                if inst is not None:
                    inst.close()
    if k_done < 0:
        # a failure can strike between writing a row and stepping: keep complete rows only
        k_done = max(_last_complete_row(data[written: k + 1]) + written, written - 1)
    wall = time.perf_counter() - wall0
    timing["wall_s"] = wall
    if sink is None:
        return RunResult(spec, names, data[: k_done + 1].copy(), status, message, wall, timing,
                         fmu_log=fmu_log, divergence=divergence)
    if k_done + 1 > written:
        sink.write(data[written: k_done + 1])
        last = written
    chunk = data[last: k_done + 1].copy()
    sink.close(status)
    return RunResult(spec, names, chunk, status, message, wall, timing, n_rows=k_done + 1, fmu_log=fmu_log,
                     divergence=divergence)


class _Stopped(Exception):
    """The stop request was seen after a step."""


def instance_class(fmi_version: int) -> type[FmuBase]:
    """The instance class of the FMUs of FMI ``fmi_version``: :class:`master.fmi.FmuInstance` (2) or
    :class:`master.fmi3.FmuInstance3` (3)."""
    if fmi_version == 3:
        from .fmi3 import FmuInstance3

        return FmuInstance3
    from .fmi import FmuInstance

    return FmuInstance


def _last_complete_row(data: np.ndarray) -> int:
    """Index of the last row whose FMU columns (plant, tde, controller) are all finite; -1 if none."""
    done = np.flatnonzero(np.isfinite(data[:, 1 + len(REFERENCE_OUTPUTS):]).all(axis=1))
    return int(done[-1]) if done.size else -1
