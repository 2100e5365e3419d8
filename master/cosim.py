"""The co-simulation master: plant FMU + controller FMU + reference + TDE buffer.

Coupling at communication points t_k = k h (k an integer counter; time is
never accumulated by t += h):

Gauss-Seidel (default, the paper's sampled-data controller, no extra delay)::

    y_k   = plant outputs at t_k
    d_k   = TDE buffer: tau(t_k - L), ddq(t_k - L) (see master.tde)
    set controller inputs (reference at t_k, q_k, dq_k, d_k); read tau_k
    controller.doStep(t_k, h)            # commits its memory with the sample t_k
    plant.tau = tau_k; plant.doStep(t_k, h)   # tau_k held over [t_k, t_k + h]

Jacobi (what third-party masters do): exactly the FMU graph Reference ->
controller <- TdeDelay, controller -> plant and TdeDelay (see master.portable)
stepped by a fixed-step Jacobi engine such as libcosim or a container FMU
(tests/integration/test_third_party.py compares them with this loop, signal by
signal). At every t_k all outputs are read first (the values after every FMU's
step at t_{k-1}), then all inputs are set from them and every FMU steps::

    y_k   = plant outputs at t_k; r_k = reference at t_k (a function of time)
    d     = delayed(k - 1): the TdeDelay FMU's output after its step at t_{k-1},
            so the TDE signals arrive one exchange late (L + h); 0 at t_0
    tau   = controller output read at t_k: tau_{k-1}, held since its step at t_{k-1}
    controller.doStep(t_k, h) on (r_k, y_k, d); plant.doStep(t_k, h) on tau

with an initial exchange at t_0 (the engines' initialization mode): the
controller gets (r_0, y_0, 0) before anything steps, so tau read at t_0 is
tau_0, which the plant then applies over the first two steps. Actuation is
one step late; the TDE buffer is fed with the torque the plant applies.

Row k of the recorded table holds the values at t_k: reference, plant outputs,
the TDE signals delivered at t_k, and the controller outputs read at t_k (with
Gauss-Seidel: computed from the sample t_k; the torque is the one applied over
[t_k, t_k + h]). The last row (t = stop time) is evaluated but not stepped.
"""
from __future__ import annotations

import ctypes
import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller_fmu.base import INPUT_NAMES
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


class Diverged(RuntimeError):
    pass


@dataclasses.dataclass
class RunConfig:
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


def run(config: RunConfig, fmu_paths: dict[str, Path] | None = None) -> RunResult:
    """Run one co-simulation; never raises for FMU errors or divergence (see RunResult.status)."""
    from .fmi import FmuError, FmuInstance

    resolved = config.validate()
    entry = resolved.entry
    fmu_dir = Path(config.fmu_dir)
    plant_path = (fmu_paths or {}).get("CablePlant", fmu_dir / "CablePlant.fmu")
    ctrl_path = (fmu_paths or {}).get(entry.fmu, fmu_dir / f"{entry.fmu}.fmu")

    h = config.step
    n = config.n_steps()
    t_grid = np.arange(n + 1, dtype=float) * h
    ref = resolved.reference.evaluate(t_grid)
    out_names = list(entry.law.output_names())
    columns = (["time"] + [f"reference.{c}" for c in REFERENCE_OUTPUTS] + [f"plant.{c}" for c in PLANT_OUTPUTS]
               + [f"tde.{c}" for c in TDE_OUTPUTS] + [f"controller.{c}" for c in out_names])
    data = np.full((n + 1, len(columns)), np.nan)
    data[:, 0] = t_grid
    data[:, 1:7] = ref
    P0, T0, C0 = 7, 7 + len(PLANT_OUTPUTS), 7 + len(PLANT_OUTPUTS) + len(TDE_OUTPUTS)

    status, message = "ok", ""
    k_done = -1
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
        p_out = plant.real_port(PLANT_OUTPUTS)
        p_in = plant.real_port(["tau[1]", "tau[2]"])
        c_in = ctrl.real_port(INPUT_NAMES)
        c_out = ctrl.real_port(out_names)
        tde = TdeBuffer(config.tde_delay_steps, h)
        timing["setup_s"] = time.perf_counter() - wall0
        loop0 = time.perf_counter()
        k_done = _loop(config.coupling, n, h, data, P0, T0, C0, plant, ctrl, p_out, p_in, c_in, c_out,
                       tde, config.divergence_limit, progress)
        timing["loop_s"] = time.perf_counter() - loop0
    except _Stop as stop:
        status, message = stop.status, stop.message
        # a failure can strike between writing a row and stepping: keep complete rows only
        k_done = stop.k_done if stop.status == "diverged" else _last_complete_row(data[: stop.k_done + 1], C0)
    except FmuError as exc:
        status, message = "failed", str(exc)
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted by the user"
    finally:
        progress.close()
        for inst in (ctrl, plant):
            if inst is not None:
                inst.close()
    if status == "ok":
        k_done = n
    elif k_done < 0 and status != "diverged":
        k_done = _last_complete_row(data, C0)
    wall = time.perf_counter() - wall0
    timing["wall_s"] = wall
    return RunResult(resolved, columns, data[: k_done + 1].copy(), status, message, wall, timing)


def _last_complete_row(data: np.ndarray, c0: int) -> int:
    done = np.flatnonzero(np.isfinite(data[:, c0:]).all(axis=1) & np.isfinite(data[:, 7:c0]).all(axis=1))
    return int(done[-1]) if done.size else -1


class _Stop(Exception):
    def __init__(self, k_done: int, status: str, message: str) -> None:
        super().__init__(message)
        self.k_done, self.status, self.message = k_done, status, message


def _loop(coupling, n, h, data, P0, T0, C0, plant, ctrl, p_out, p_in, c_in, c_out, tde, limit,
          progress) -> int:
    """The stepping loop; values travel between the FMUs and the result table without copies.

    ``data`` is C-contiguous: row k starts at ``base = address + k * row_bytes``, the plant's
    outputs are read straight into row k's plant columns and the controller's into its
    controller columns; the plant's torque is sent from there. The controller's inputs
    (reference, q, dq, TDE) are gathered into one buffer: the reference and the plant's q, dq
    are adjacent in the row (columns 1..10) and go over with one memmove.
    """
    from .fmi import FmuError

    if data.dtype != np.float64 or not data.flags.c_contiguous:
        raise ValueError("the result table must be a C-contiguous float64 array")
    ncol = data.shape[1]
    row_bytes = 8 * ncol
    addr0 = data.ctypes.data
    # flat[k * ncol + j] is data[k, j]; a memoryview gives and takes Python floats (numpy scalars are slower)
    flat = memoryview(data.reshape(-1)).cast("B").cast("d")
    memmove = ctypes.memmove
    pc, cc = plant._component, ctrl._component
    p_get, p_set, p_step = plant.get_real_at, plant.set_real_at, plant.do_step_raw
    c_get, c_set, c_step = ctrl.get_real_at, ctrl.set_real_at, ctrl.do_step_raw
    p_out_vr, p_out_n = p_out.vr_address, p_out.n
    p_in_vr = p_in.vr_address
    c_in_vr, c_in_addr, c_in_n = c_in.vr_address, c_in.address, c_in.n
    c_out_vr, c_out_n = c_out.vr_address, c_out.n
    cin = c_in._buf  # ctypes array: element stores are cheap
    assert P0 == 7 and c_in_n == 14  # reference (1..6) and q, dq (7..10) are adjacent in a row
    gauss_seidel = coupling == "gauss-seidel"
    isfinite = math.isfinite
    delayed, push_dq, push_tau = tde.delayed, tde.push_dq, tde.push_tau
    d_next = None
    k = 0

    def check(status, inst, what):
        if status > 1:
            inst._fail(what, status)

    try:
        for k in range(n + 1):
            t = k * h
            base = addr0 + k * row_bytes
            off = k * ncol
            st = p_get(pc, p_out_vr, p_out_n, base + 8 * P0)  # plant outputs at t_k -> row k
            if st > 1:
                check(st, plant, "getReal")
            q1, q2, dq1, dq2 = flat[off + 7], flat[off + 8], flat[off + 9], flat[off + 10]
            push_dq(k, dq1, dq2)
            d = delayed(k)
            if not gauss_seidel:
                # Jacobi, as an FMI engine runs the FMU graph (Reference, TdeDelay, controller, plant):
                # the TDE signals reach the controller one exchange late, delayed(k - 1) (the TdeDelay
                # FMU's output after its step at t_{k-1}); at t_0 an initial exchange (the engines'
                # initialization mode) gives the controller its inputs at t_0 and 0 for the TDE signals.
                if k == 0:
                    d_next, d = d, (0.0, 0.0, 0.0, 0.0)
                else:
                    d, d_next = d_next, d
            flat[off + T0], flat[off + T0 + 1], flat[off + T0 + 2], flat[off + T0 + 3] = d
            if gauss_seidel or k == 0:
                memmove(c_in_addr, base + 8, 80)  # qd, dqd, ddqd, q, dq
                cin[10], cin[11], cin[12], cin[13] = d
                st = c_set(cc, c_in_vr, c_in_n, c_in_addr)
                if st > 1:
                    check(st, ctrl, "setReal")
            # Gauss-Seidel: tau_k for the inputs just set; Jacobi (k >= 1): held since the step at t_{k-1}
            st = c_get(cc, c_out_vr, c_out_n, base + 8 * C0)
            if st > 1:
                check(st, ctrl, "getReal")
            tau1, tau2 = flat[off + C0], flat[off + C0 + 1]
            if not (abs(q1) < limit and abs(q2) < limit and isfinite(dq1) and isfinite(dq2)):
                raise _Stop(k, "diverged", f"the plant diverged at t = {t:.6g} s: q = ({q1:.6g}, {q2:.6g}) rad, "
                            f"dq = ({dq1:.6g}, {dq2:.6g}) rad/s (limit |q| < {limit} rad)")
            if not (isfinite(tau1) and isfinite(tau2)):
                raise _Stop(k, "diverged", f"the controller's torque is not finite at t = {t:.6g} s: "
                            f"tau = ({tau1!r}, {tau2!r}) N.m")
            if k == n:
                break
            if not gauss_seidel:  # the controller's sample k: (r_k, y_k, delayed(k - 1))
                memmove(c_in_addr, base + 8, 80)
                cin[10], cin[11], cin[12], cin[13] = d
                st = c_set(cc, c_in_vr, c_in_n, c_in_addr)
                if st > 1:
                    check(st, ctrl, "setReal")
            push_tau(k, tau1, tau2)
            st = p_set(pc, p_in_vr, 2, base + 8 * C0)  # tau_k, straight from row k
            if st > 1:
                check(st, plant, "setReal")
            st = c_step(cc, t, h, 1)
            if st > 1:
                check(st, ctrl, f"doStep(t = {t:.6g} s, h = {h:g} s)")
            st = p_step(pc, t, h, 1)
            if st > 1:
                check(st, plant, f"doStep(t = {t:.6g} s, h = {h:g} s)")
            if k % 1000 == 0:
                progress.update(k, t)
    except FmuError as exc:
        raise _Stop(k, "failed", f"at t = {k * h:.6g} s (step {k}): {exc}") from None
    except KeyboardInterrupt:
        raise _Stop(k, "interrupted", f"interrupted by the user at t = {k * h:.6g} s") from None
    return n
