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
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from fmu_support.paramspec import ParameterError, flat_dict, replace_flat
from plant_fmu.params import PlantParams
from signal_fmu.reference import REFERENCE_OUTPUTS, SCENARIOS
from signal_fmu.tde_buffer import TdeBuffer

from .controllers import ControllerEntry, get_controller

PLANT_OUTPUTS = tuple(f"{b}[{i}]" for b in ("q", "dq", "ddq", "theta", "dtheta", "tau_j") for i in (1, 2))
TDE_OUTPUTS = ("tau_delayed[1]", "tau_delayed[2]", "ddq_delayed[1]", "ddq_delayed[2]")
COUPLINGS = ("gauss-seidel", "jacobi")
COMPONENTS = ("plant", "controller", "reference")


class ConfigError(ValueError):
    """A run configuration value that is not allowed (the message names it)."""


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
    entry: ControllerEntry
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
    """The recorded table of one run (row k at t_k) and how the run ended."""

    resolved: ResolvedConfig
    columns: list[str]
    data: np.ndarray  # rows completed, all columns
    status: str  # "ok" | "failed" | "diverged" | "interrupted"
    message: str
    wall_time: float
    timing: dict[str, float]

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]


class _Progress:
    """A progress bar on stderr, shown once a run has taken 2 s."""

    def __init__(self, total: int, enabled: bool | None) -> None:
        self.total = total
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.t0 = time.perf_counter()
        self.shown = False

    def update(self, k: int, t: float) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        if not self.shown and elapsed < 2.0:
            return
        self.shown = True
        frac = k / self.total
        bar = "#" * int(30 * frac)
        eta = elapsed / frac - elapsed if frac > 0 else float("nan")
        sys.stderr.write(f"\r  [{bar:<30}] {100 * frac:5.1f}%  t = {t:7.3f} s  eta {eta:5.1f} s ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\n")


def run(config: RunConfig | ResolvedConfig, fmu_paths: dict[str, Path] | None = None) -> RunResult:
    """Run one co-simulation; never raises for FMU errors or divergence (see RunResult.status).

    A RunConfig is validated first (ConfigError); a ResolvedConfig is used as it is.
    """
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
    t_grid = np.arange(n + 1, dtype=float) * h
    columns = (["time"] + [f"reference.{c}" for c in REFERENCE_OUTPUTS] + [f"plant.{c}" for c in PLANT_OUTPUTS]
               + [f"tde.{c}" for c in TDE_OUTPUTS] + [f"controller.{c}" for c in entry.law.output_names()])
    data = np.full((n + 1, len(columns)), np.nan)
    data[:, 0] = t_grid
    data[:, 1:7] = resolved.reference.evaluate(t_grid)
    step = STEPS[config.coupling]

    status, message = "ok", ""
    k = k_done = -1
    timing = {}
    plant = ctrl = None
    progress = _Progress(n, config.progress)
    wall0 = time.perf_counter()
    try:
        plant = FmuInstance(plant_path, "plant")
        ctrl = FmuInstance(ctrl_path, "controller")
        p_start, c_start = resolved.fmu_start_values()
        plant.initialize(0.0, config.stop_time, p_start)
        ctrl.initialize(0.0, config.stop_time, c_start)
        loop = ClosedLoop(plant, ctrl, TdeBuffer(config.tde_delay_steps, h), data, columns, h,
                          config.divergence_limit)
        timing["setup_s"] = time.perf_counter() - wall0
        loop0 = time.perf_counter()
        for k in range(n + 1):
            step(loop, k)
            if k % 1000 == 0 and k < n:
                progress.update(k, k * h)
        timing["loop_s"] = time.perf_counter() - loop0
        k_done = n
    except Divergence as exc:
        status, message, k_done = "diverged", str(exc), k
    except FmuError as exc:
        status, message = "failed", f"at t = {k * h:.6g} s (step {k}): {exc}" if k >= 0 else str(exc)
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted by the user" + (f" at t = {k * h:.6g} s" if k >= 0 else "")
    finally:
        progress.close()
        for inst in (ctrl, plant):
            if inst is not None:
                inst.close()
    if status in ("failed", "interrupted"):
        # a failure can strike between writing a row and stepping: keep complete rows only
        k_done = _last_complete_row(data[: k + 1])
    wall = time.perf_counter() - wall0
    timing["wall_s"] = wall
    return RunResult(resolved, columns, data[: k_done + 1].copy(), status, message, wall, timing)


def _last_complete_row(data: np.ndarray) -> int:
    """Index of the last row whose FMU columns (plant, tde, controller) are all finite; -1 if none."""
    done = np.flatnonzero(np.isfinite(data[:, 1 + len(REFERENCE_OUTPUTS):]).all(axis=1))
    return int(done[-1]) if done.size else -1
