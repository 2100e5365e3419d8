"""The co-simulation master: plant FMU + controller FMU + reference + TDE buffer.

``RunConfig.validate()`` checks a configuration and resolves its parameter
sets (:class:`ResolvedConfig`); ``run`` executes one resolved run and records
every signal at the communication points t_k = k h in the order of
``RunResult.columns``. The couplings (Gauss-Seidel, Jacobi) and their timing
are described in :mod:`master.coupling`.
"""
from __future__ import annotations

import dataclasses
import math
import mmap
import sys
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from controller_fmu.base import ControllerSpec
from fmu_support.paramspec import ParameterError, flat_dict, replace_flat
from plant_fmu.params import PlantParams
from signal_fmu.reference import REFERENCE_OUTPUTS, SCENARIOS
from signal_fmu.tde_buffer import TdeBuffer

from .errors import ConfigError
from .registry import get_controller

PLANT_OUTPUTS = tuple(f"{b}[{i}]" for b in ("q", "dq", "ddq", "theta", "dtheta", "tau_j") for i in (1, 2))
TDE_OUTPUTS = ("tau_delayed[1]", "tau_delayed[2]", "ddq_delayed[1]", "ddq_delayed[2]")
COUPLINGS = ("gauss-seidel", "jacobi", "dependency")
COMPONENTS = ("plant", "controller", "reference")


@dataclasses.dataclass
class RunConfig:
    """The settings of one run (the CLI's run options); ``validate`` checks and resolves them."""

    controller: str = "pid_fontsm"
    scenario: str = "sine"
    stop_time: float = 20.0
    step: float = 1e-3
    tde_delay_steps: int = 1
    coupling: str = "gauss-seidel"
    overrides: dict[str, float | int] = dataclasses.field(default_factory=dict)  # "plant.m2": 1.5
    fmu_dir: str = "fmus"
    divergence_limit: float = 100.0  # rad; |q_i| beyond it stops the run
    progress: bool | None = None  # None: on when stderr is a terminal and the run is long

    # -------------------------------------------------------------- checks
    def n_steps(self) -> int:
        """n = stop_time / h: the rows t_0 .. t_n."""
        return int(round(self.stop_time / self.step))

    def validate(self) -> ResolvedConfig:
        """Check every value; return the resolved parameter sets (raises ConfigError)."""
        def finite_pos(name, v):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{name} = {v!r} is not allowed: must be a finite number > 0")
        finite_pos("step", self.step)
        finite_pos("stop-time", self.stop_time)
        finite_pos("divergence-limit", self.divergence_limit)
        n = self.stop_time / self.step
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(f"stop-time = {self.stop_time!r} is not allowed: must be a whole number of steps "
                              f"(step = {self.step!r} s)")
        if round(n) > 50_000_000:
            raise ConfigError(f"stop-time = {self.stop_time!r} is not allowed: more than 5e7 steps")
        if isinstance(self.tde_delay_steps, bool) or not isinstance(self.tde_delay_steps, int) \
                or self.tde_delay_steps < 1:
            raise ConfigError(f"tde-delay-steps = {self.tde_delay_steps!r} is not allowed: must be an integer >= 1")
        if self.tde_delay_steps >= round(n):
            raise ConfigError(f"tde-delay-steps = {self.tde_delay_steps!r} is not allowed: must be smaller than "
                              f"the number of steps ({round(n)})")
        if self.coupling not in COUPLINGS:
            raise ConfigError(f"coupling = {self.coupling!r} is not allowed: choose one of {', '.join(COUPLINGS)}")
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"scenario = {self.scenario!r} is not allowed: choose one of {', '.join(SCENARIOS)}")
        try:
            entry = get_controller(self.controller)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        groups: dict[str, dict[str, Any]] = {c: {} for c in COMPONENTS}
        for key, value in self.overrides.items():
            comp, _, name = key.partition(".")
            if comp not in groups or not name:
                raise ConfigError(f"--set {key}: the name must be COMPONENT.VARIABLE with COMPONENT one of "
                                  f"{', '.join(COMPONENTS)} (e.g. plant.m2, controller.K_p[1])")
            groups[comp][name] = value
        if "sample_period" in groups["controller"]:
            raise ConfigError("--set controller.sample_period is not allowed: it is set from --step")
        try:
            plant = replace_flat(PlantParams(), groups["plant"], "plant")
            controller = replace_flat(entry.default_params(), groups["controller"], "controller")
            reference = replace_flat(SCENARIOS[self.scenario](), groups["reference"], "reference")
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
        return ResolvedConfig(self, entry, plant, controller, reference)


@dataclasses.dataclass
class ResolvedConfig:
    """A validated RunConfig with its controller and its plant, controller and reference parameters."""

    config: RunConfig
    entry: ControllerSpec
    plant: PlantParams
    controller: Any
    reference: Any

    def fmu_start_values(self) -> tuple[dict, dict]:
        """Start values that differ from the FMUs' defaults (what the master sets)."""
        pdef = flat_dict(PlantParams())
        cdef = flat_dict(self.entry.law.Params())
        plant = {k: v for k, v in flat_dict(self.plant).items() if pdef[k] != v}
        ctrl = {k: v for k, v in flat_dict(self.controller).items() if cdef[k] != v}
        ctrl["sample_period"] = self.config.step
        return plant, ctrl


@dataclasses.dataclass
class RunResult:
    """The recorded table of one run (row k at t_k) and how the run ended.

    ``data`` holds every completed row, or, for a run given a ``sink``, the
    last block written to it; ``n_rows`` counts the completed rows either way.
    """

    resolved: ResolvedConfig
    columns: list[str]
    data: np.ndarray  # rows completed (with a sink: the last block), all columns
    status: str  # "ok" | "failed" | "diverged" | "interrupted"
    message: str
    wall_time: float
    timing: dict[str, float]
    n_rows: int = -1  # -1: len(data)
    fmu_log: str = ""  # the failing FMU's last log messages, tracebacks included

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

    def clear(self) -> None:
        self._set = False

    def is_set(self) -> bool:
        return self._set


class Sink(Protocol):
    """Where ``run`` streams the completed rows: ``open``, then ``write`` per block, then ``close``."""

    def open(self, columns: list[str]) -> None: ...

    def write(self, block: np.ndarray) -> None: ...  # float64, shape (m, len(columns))

    def close(self, status: str) -> None: ...


BLOCK_ROWS = 1000  # rows per block streamed to a sink, and per progress update
# reserve no swap for the rows not yet reached (Linux MAP_NORESERVE, which older mmap modules do not name)
_NORESERVE = getattr(mmap, "MAP_NORESERVE", 0x4000 if sys.platform.startswith("linux") else 0)


class _Table:
    """The result table of n + 1 rows that ClosedLoop fills, prepared block by block.

    Without a sink it is an ordinary array. With a sink it is an anonymous
    memory map reserved for all rows: a block's pages are released once the
    block is written, so the resident memory stays that of a few blocks.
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


def _progress_bar(total: int, enabled: bool | None):
    """A tqdm bar on stderr over the steps; ``enabled`` None: when stderr is a terminal, once the run has taken 2 s."""
    from tqdm import tqdm
    show = sys.stderr.isatty() if enabled is None else enabled
    return tqdm(total=total, disable=not show, delay=2.0 if enabled is None else 0.0, unit="step",
                unit_scale=True, file=sys.stderr, dynamic_ncols=True, mininterval=0.5)


def run(config: RunConfig | ResolvedConfig, fmu_paths: dict[str, Path] | None = None, *,
        instances: tuple[Any, Any] | None = None, sink: Sink | None = None,
        stop: StopRequest | Any | None = None) -> RunResult:
    """Run one co-simulation; never raises for FMU errors or divergence (see RunResult.status).

    A RunConfig is validated first (ConfigError); a ResolvedConfig is used as it is.
    ``instances``: an instantiated ``(plant, controller)`` pair of
    :class:`master.fmi.FmuInstance`, reset and initialized here and left to the
    caller (not freed); by default the FMUs are instantiated and freed here.
    ``sink``: receives the completed rows in blocks of ``BLOCK_ROWS`` as the run
    proceeds, then ``close(status)``; ``RunResult.data`` then holds only the
    last block, and ``timing`` gets ``sink_s``, the time spent in ``write``
    (part of ``loop_s``). ``stop``: checked once per step (between FMU calls); when set,
    the run ends with status "interrupted" after the rows completed so far.
    """
    from .build.fmus import verify_fmu
    from .coupling import STEPS, ClosedLoop, Divergence
    from .fmi import FmuError, FmuInstance

    resolved = config if isinstance(config, ResolvedConfig) else config.validate()
    config = resolved.config
    entry = resolved.entry
    fmu_dir = Path(config.fmu_dir)
    plant_path = (fmu_paths or {}).get("CablePlant", fmu_dir / "CablePlant.fmu")
    ctrl_path = (fmu_paths or {}).get(entry.fmu, fmu_dir / f"{entry.fmu}.fmu")

    h = config.step
    n = config.n_steps()
    columns = (["time"] + [f"reference.{c}" for c in REFERENCE_OUTPUTS] + [f"plant.{c}" for c in PLANT_OUTPUTS]
               + [f"tde.{c}" for c in TDE_OUTPUTS] + [f"controller.{c}" for c in entry.law.output_names()])
    table = _Table(n + 1, columns, resolved.reference, h, streamed=sink is not None)
    data = table.data
    step = STEPS[config.coupling]
    stopped = (stop if stop is not None else StopRequest()).is_set

    status, message, fmu_log = "ok", "", ""
    k = k_done = -1
    written = last = 0  # rows given to the sink; the first row of the last block
    timing = {}
    plant = ctrl = None
    progress = _progress_bar(n, config.progress)
    wall0 = time.perf_counter()
    try:
        if sink is not None:
            sink.open(columns)
        if instances is None:
            for path in (plant_path, ctrl_path):
                if (problem := verify_fmu(path)) is not None:
                    raise FmuError(problem)
            plant = FmuInstance(plant_path, "plant")
            ctrl = FmuInstance(ctrl_path, "controller")
        else:
            plant, ctrl = instances
            plant.reset()
            ctrl.reset()
        p_start, c_start = resolved.fmu_start_values()
        plant.initialize(0.0, config.stop_time, p_start)
        ctrl.initialize(0.0, config.stop_time, c_start)
        loop = ClosedLoop(plant, ctrl, TdeBuffer(config.tde_delay_steps, h), data, columns, h,
                          config.divergence_limit)
        timing["setup_s"] = time.perf_counter() - wall0
        loop0 = time.perf_counter()
        for k0 in range(0, n + 1, BLOCK_ROWS):
            k1 = min(k0 + BLOCK_ROWS, n + 1)
            table.prepare(k0, k1)
            for k in range(k0, k1):
                step(loop, k)
                if stopped():
                    raise _Stopped
            if sink is not None:
                w0 = time.perf_counter()
                sink.write(data[k0:k1])
                timing["sink_s"] = timing.get("sink_s", 0.0) + time.perf_counter() - w0
                table.release(k0)  # the rows before this block; this block is kept as the last one
                last, written = k0, k1
            progress.set_postfix_str(f"t = {(k1 - 1) * h:.3f} s", refresh=False)
            progress.update(min(k1, n) - progress.n)
        timing["loop_s"] = time.perf_counter() - loop0
        k_done = n
    except _Stopped:
        status, message, k_done = "interrupted", f"stopped at t = {k * h:.6g} s (step {k} of {n})", k
    except Divergence as exc:
        status, message, k_done = "diverged", str(exc), k
    except FmuError as exc:
        # the plant FMU refuses a step whose state runs away (PlantDiverged): the run diverged
        status = "diverged" if "PlantDiverged" in exc.reason else "failed"
        message = f"at t = {k * h:.6g} s (step {k}): {exc}" if k >= 0 else str(exc)
        fmu_log = exc.log
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted by the user" + (f" at t = {k * h:.6g} s" if k >= 0 else "")
    finally:
        progress.close()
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
        return RunResult(resolved, columns, data[: k_done + 1].copy(), status, message, wall, timing,
                         fmu_log=fmu_log)
    if k_done + 1 > written:
        sink.write(data[written: k_done + 1])
        last = written
    block = data[last: k_done + 1].copy()
    sink.close(status)
    return RunResult(resolved, columns, block, status, message, wall, timing, n_rows=k_done + 1, fmu_log=fmu_log)


class _Stopped(Exception):
    """The stop request was seen after a step."""


def _last_complete_row(data: np.ndarray) -> int:
    """Index of the last row whose FMU columns (plant, tde, controller) are all finite; -1 if none."""
    done = np.flatnonzero(np.isfinite(data[:, 1 + len(REFERENCE_OUTPUTS):]).all(axis=1))
    return int(done[-1]) if done.size else -1
