"""The exchanges of the closed loop at the communication points t_k = k h.

k is an integer counter: time is never accumulated by t += h. A coupling is a
function ``step(loop, k)`` over a :class:`ClosedLoop`: it fills row k of the
result table (the values at t_k) and, for k < n, steps both FMUs from t_k to
t_k + h; the last row (t_n = stop time) is evaluated but not stepped. ``y`` are
the plant's outputs, ``r`` the reference, ``d`` the TDE signals (tau(t - L),
ddq(t - L), eq. 15, from :class:`~signal_fmu.tde_buffer.TdeBuffer`). The
couplings differ only in the order of ClosedLoop's exchanges; another order is
another such function in ``STEPS``.

Gauss-Seidel (the paper's sampled-data controller, no extra delay)::

    y_k = plant outputs at t_k;  d_k = delayed(k)
    set controller inputs (r_k, q_k, dq_k, d_k); read tau_k
    controller.doStep(t_k, h)                  # commits its memory with the sample t_k
    plant.tau = tau_k; plant.doStep(t_k, h)    # tau_k held over [t_k, t_k + h]

Jacobi, as a fixed-step FMI engine (libcosim, a container FMU) runs the FMU
graph Reference -> controller <- TdeDelay, controller -> plant and TdeDelay
(see master.export.loop): at every t_k all outputs are read first (the values
after every FMU's step at t_{k-1}), then all inputs are set and every FMU steps::

    y_k = plant outputs at t_k;  r_k = reference at t_k (a function of time)
    d   = delayed(k - 1): the TdeDelay FMU's output after its step at t_{k-1},
          so the TDE signals arrive one exchange late (L + h); 0 at t_0
    tau = controller output read at t_k: tau_{k-1}, held since its step at t_{k-1}
    controller.doStep(t_k, h) on (r_k, y_k, d); plant.doStep(t_k, h) on tau

with an initial exchange at t_0 (the engines' initialization mode): the
controller gets (r_0, y_0, 0) before anything steps, so tau read at t_0 is
tau_0, which the plant then applies over the first two steps. Actuation is one
step late; the TDE buffer is fed with the torque the plant applies.

Dependency-ordered, as OMSimulator's weakly coupled master runs the FMU graph
(:class:`DependencyMaster`): after every step, each FMU's outputs that depend on no
input are read first, then inputs are set and the dependent outputs read in a
topological order of the graph (connections, and each output's declared
``ModelStructure`` dependencies on its FMU's inputs)::

    plant y_k (no input dependencies) -> TDE delayed(k) (depends on dq_k)
    -> controller tau_k (depends on r_k, y_k, d_k) -> plant.tau, TDE tau; every FMU steps

On this graph that is the Gauss-Seidel sequence of ClosedLoop's exchanges.

Row k holds the reference, the plant outputs, the TDE signals delivered at t_k
and the controller outputs read at t_k (with Gauss-Seidel computed from the
sample t_k); the torque in row k is the one applied over [t_k, t_k + h].
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from controller_fmu.base import INPUT_NAMES
from signal_fmu.tde_buffer import TdeBuffer

from .fmi import FmuBase

NO_TDE = (0.0, 0.0, 0.0, 0.0)


class Divergence(Exception):
    """The plant's state or the controller's torque left the admissible range.

    The message is one short line: when, which joint's quantity, its value and the limit. ``details`` holds
    the same as data and the state at that time (``{"t": s, "variable": "plant.q[1]", "value": .., "limit":
    "|q| < 100 rad", "state": {name: value}}``), for the run's sidecar.
    """

    def __init__(self, message: str, details: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.details = details or {}


#: the plant state of PlantDiverged's message, in its order, with its units
PLANT_STATE = (("q[1]", "rad"), ("q[2]", "rad"), ("dq[1]", "rad/s"), ("dq[2]", "rad/s"), ("theta[1]", "rad"),
               ("theta[2]", "rad"), ("dtheta[1]", "rad/s"), ("dtheta[2]", "rad/s"))


def plant_divergence(reason: str, t: float) -> Divergence:
    """The :class:`Divergence` of the plant FMU's PlantDiverged error ``reason`` (its step from ``t`` [s]): the
    first state variable beyond the plant's bound (or not finite), with the state and torque it reports."""
    from plant_fmu.kernels import MAX_STATE

    def number(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            return math.nan

    state_text = re.search(r"rad/s: \[([^\]]*)\]", reason)
    values = [number(v) for v in state_text.group(1).split(",")] if state_text else []
    tau = re.search(r"\(tau = ([^,]+), ([^ ]+) N\.m\)", reason)
    state = {f"plant.{name}": v for (name, _), v in zip(PLANT_STATE, values)}
    if tau:
        state.update({"controller.tau[1]": number(tau.group(1)), "controller.tau[2]": number(tau.group(2))})
    where = f"the plant diverged in the step from t = {t:.6g} s"
    for (name, unit), v in zip(PLANT_STATE, values):
        if not abs(v) <= MAX_STATE:
            base, joint = name[:-3], name[-2]
            limit = f"|{base}| <= {MAX_STATE:g} {unit}"
            return Divergence(f"{where}: joint {joint} {base} = {v:.4g} {unit}, beyond the plant's bound {limit}",
                              {"t": t, "variable": f"plant.{name}", "value": v, "limit": limit, "state": state})
    cause = reason.split(": ", 1)[-1] if "Error:" in reason else "its arithmetic failed"
    return Divergence(f"{where}: {cause}", {"t": t, "variable": None, "value": None, "limit": None, "state": state})


class ClosedLoop:
    """Plant and controller FMUs, the TDE buffer and the result table ``data`` of one run.

    ``data`` is C-contiguous float64 with the columns ``columns`` (time,
    reference.*, plant.*, tde.*, controller.*); the FMUs' ports read into and
    write from its rows. The controller's first ten inputs (reference, q, dq)
    are adjacent in a row and are sent from there.
    """

    def __init__(self, plant: FmuBase, controller: FmuBase, tde: TdeBuffer, data: np.ndarray,
                 columns: Sequence[str], h: float, limit: float) -> None:
        if data.dtype != np.float64 or not data.flags.c_contiguous:
            raise ValueError("the result table must be a C-contiguous float64 array")
        names: dict[str, list[str]] = {}  # component -> its recorded variables, in column order
        for c in columns:
            comp, _, name = c.partition(".")
            names.setdefault(comp, []).append(name)
        col = list(columns).index
        self.plant, self.controller, self.tde = plant, controller, tde
        self.n, self.h, self.limit = data.shape[0] - 1, h, limit
        self.y = plant.real_port(names["plant"])  # q, dq first
        self.tau = plant.real_port(["tau[1]", "tau[2]"])
        self.u = controller.real_port(INPUT_NAMES)
        self.out = controller.real_port(names["controller"])  # tau first
        self.y0, self.d0, self.out0 = col("plant.q[1]"), col("tde.tau_delayed[1]"), col("controller.tau[1]")
        self.u0 = col("reference.qd[1]")
        if [c.partition(".")[2] for c in columns[self.u0: self.u0 + 10]] != list(INPUT_NAMES[:10]) \
                or list(INPUT_NAMES[10:]) != names["tde"] or names["controller"][:2] != ["tau[1]", "tau[2]"]:
            raise ValueError("columns: reference, q, dq must be adjacent in the controller's input order")
        self.ncol = data.shape[1]
        self.values = data.data.cast("B").cast("d")  # values[k * ncol + j]: data[k, j] as a Python float
        # address of a column span in row k: its address in row 0 + k * row_bytes
        address0, self._row_bytes = data.ctypes.data, 8 * self.ncol
        self._y_at, self._out_at = address0 + 8 * self.y0, address0 + 8 * self.out0
        self.tde_pending = NO_TDE  # Jacobi: the TDE signals the controller gets at the next exchange

    # ------------------------------------------------------------ exchanges
    def read_plant(self, k: int) -> tuple[float, float, float, float]:
        """Plant outputs at t_k into row k; dq_k into the TDE buffer. Returns (q_1, q_2, dq_1, dq_2)."""
        self.y.read_into(self._y_at + k * self._row_bytes)
        v, j = self.values, k * self.ncol + self.y0
        y = v[j], v[j + 1], v[j + 2], v[j + 3]
        self.tde.push_dq(k, y[2], y[3])
        return y

    def record_tde(self, k: int, d: tuple[float, float, float, float]) -> None:
        """The TDE signals delivered at t_k into row k."""
        v, j = self.values, k * self.ncol + self.d0
        v[j], v[j + 1], v[j + 2], v[j + 3] = d

    def set_controller_inputs(self, k: int, d: tuple[float, float, float, float]) -> None:
        """Controller inputs (r_k, q_k, dq_k, d): the first ten straight from row k."""
        j = k * self.ncol + self.u0
        self.u.write_joined(self.values[j: j + 10], d)

    def read_controller(self, k: int) -> tuple[float, float]:
        """Controller outputs into row k. Returns the torque (tau_1, tau_2)."""
        self.out.read_into(self._out_at + k * self._row_bytes)
        v, j = self.values, k * self.ncol + self.out0
        return v[j], v[j + 1]

    def check(self, k: int, y: tuple[float, float, float, float], tau: tuple[float, float]) -> None:
        """Raise Divergence unless |q_i| < limit, dq finite and tau finite."""
        q1, q2, dq1, dq2 = y
        limit, isfinite = self.limit, math.isfinite
        if not (abs(q1) < limit and abs(q2) < limit and isfinite(dq1) and isfinite(dq2)
                and isfinite(tau[0]) and isfinite(tau[1])):
            raise self.divergence(k, y, tau)

    def divergence(self, k: int, y: tuple[float, float, float, float], tau: tuple[float, float]) -> Divergence:
        """The Divergence that :meth:`check` raises at row k: the first quantity out of range, the state in
        its details."""
        t, (q1, q2, dq1, dq2) = k * self.h, y
        state = {"plant.q[1]": q1, "plant.q[2]": q2, "plant.dq[1]": dq1, "plant.dq[2]": dq2,
                 "controller.tau[1]": tau[0], "controller.tau[2]": tau[1]}
        checks = [(f"plant.q[{i}]", v, f"|q| < {self.limit:g} rad", abs(v) < self.limit) for i, v in ((1, q1), (2, q2))]
        checks += [(f"plant.dq[{i}]", v, "finite", math.isfinite(v)) for i, v in ((1, dq1), (2, dq2))]
        checks += [(f"controller.tau[{i}]", v, "finite", math.isfinite(v)) for i, v in ((1, tau[0]), (2, tau[1]))]
        name, value, limit = next((n, v, lim) for n, v, lim, ok in checks if not ok)
        component, _, variable = name.partition(".")
        base, joint = variable[:-3], variable[-2]
        unit = {"q": "rad", "dq": "rad/s", "tau": "N.m"}[base]
        who = "the plant diverged" if component == "plant" else "the controller's torque is not finite"
        beyond = f"beyond the limit {limit}" if limit != "finite" else "not finite"
        return Divergence(f"{who} at t = {t:.6g} s: joint {joint} {base} = {value:.4g} {unit}, {beyond}",
                          {"t": t, "variable": name, "value": value, "limit": limit, "state": state})

    def apply_torque(self, k: int, tau: tuple[float, float]) -> None:
        """tau (row k's) over [t_k, t_k + h]: into the TDE buffer and the plant's input."""
        self.tde.push_tau(k, tau[0], tau[1])
        self.tau.write_from(self._out_at + k * self._row_bytes)


# -------------------------------------------------------------- couplings
def gauss_seidel_step(loop: ClosedLoop, k: int) -> None:
    """The controller samples y_k and d_k; its tau_k acts over [t_k, t_k + h]."""
    y = loop.read_plant(k)
    d = loop.tde.delayed(k)
    loop.record_tde(k, d)
    loop.set_controller_inputs(k, d)
    tau = loop.read_controller(k)
    loop.check(k, y, tau)
    if k < loop.n:
        loop.apply_torque(k, tau)
        loop.controller.do_step(k * loop.h, loop.h)
        loop.plant.do_step(k * loop.h, loop.h)


def jacobi_step(loop: ClosedLoop, k: int) -> None:
    """All outputs first (tau held since t_{k-1}, d = delayed(k - 1)), then all inputs, then the steps."""
    y = loop.read_plant(k)
    d, loop.tde_pending = loop.tde_pending, loop.tde.delayed(k)
    loop.record_tde(k, d)
    if k == 0:
        loop.set_controller_inputs(k, d)  # the initial exchange: (r_0, y_0, 0)
    tau = loop.read_controller(k)
    loop.check(k, y, tau)
    if k < loop.n:
        loop.set_controller_inputs(k, d)
        loop.apply_torque(k, tau)
        loop.controller.do_step(k * loop.h, loop.h)
        loop.plant.do_step(k * loop.h, loop.h)


def dependency_step(loop: ClosedLoop, k: int) -> None:
    """Direct feedthrough propagated in dependency order (see the module docstring): plant outputs,
    TDE signals, controller outputs, then the plant's torque; every FMU then steps."""
    gauss_seidel_step(loop, k)


STEPS: dict[str, Callable[[ClosedLoop, int], None]] = {"gauss-seidel": gauss_seidel_step, "jacobi": jacobi_step,
                                                       "dependency": dependency_step}


# ------------------------------------------------- a generic FMU-graph master
Port = tuple[str, str]  # (component, variable)


def dependency_order(inputs: Mapping[str, Iterable[str]], outputs: Mapping[str, Mapping[str, Iterable[str]]],
                     connections: Iterable[tuple[str, str, str, str]]) -> list[tuple[str, Port]]:
    """The exchange order of a weakly coupled master: ("get", output) and ("set", input) steps.

    ``inputs``: component -> its connected input names; ``outputs``: component -> {output:
    the inputs it depends on (ModelStructure)}; ``connections``: (start component, output,
    end component, input). Outputs that depend on no input come first, in component
    order; then every port as soon as what it depends on is done (Kahn's algorithm in
    declaration order). An algebraic loop raises ValueError.
    """
    before: dict[Port, list[Port]] = {}
    for comp, outs in outputs.items():
        for out, deps in outs.items():
            before[(comp, out)] = [(comp, d) for d in deps if d in set(inputs.get(comp, ()))]
    for a, ac, b, bc in connections:
        before.setdefault((b, bc), []).append((a, ac))
    done: set[Port] = set()
    order: list[tuple[str, Port]] = []
    pending = [p for p in before if not before[p]] + [p for p in before if before[p]]
    while pending:
        ready = [p for p in pending if all(q in done for q in before[p])]
        if not ready:
            raise ValueError(f"algebraic loop through {', '.join('.'.join(p) for p in pending)}")
        for p in ready:
            order.append(("get" if p[1] in outputs.get(p[0], {}) else "set", p))
            done.add(p)
        pending = [p for p in pending if p not in done]
    return order


class DependencyMaster:
    """A fixed-step master over fmpy FMU2Slave instances that exchanges in :func:`dependency_order`.

    ``fmus``: component -> (instance, fmpy model description), instantiated, with their
    parameters set. :meth:`initialize` runs the first exchange in initialization mode;
    each :meth:`step` steps every FMU from t_k = k h (in component order) and exchanges at
    t_{k+1}. Real variables only.
    """

    def __init__(self, fmus: Mapping[str, tuple[Any, Any]], connections: Sequence[tuple[str, str, str, str]]) -> None:
        self.fmus = {c: inst for c, (inst, _) in fmus.items()}
        vr = {c: {v.name: v.valueReference for v in md.modelVariables} for c, (_, md) in fmus.items()}
        outputs = {c: {u.variable.name: self._dependencies(u, md) for u in md.outputs} for c, (_, md) in fmus.items()}
        inputs: dict[str, list[str]] = {}
        source: dict[Port, Port] = {}
        for a, ac, b, bc in connections:
            inputs.setdefault(b, []).append(bc)
            source[(b, bc)] = (a, ac)
        self.order = [(kind, comp, vr[comp][name], source.get((comp, name)))
                      for kind, (comp, name) in dependency_order(inputs, outputs, connections)]
        self.vr = vr
        self.values: dict[Port, float] = {}

    @staticmethod
    def _dependencies(unknown: Any, md: Any) -> list[str]:
        """The inputs an output depends on; no ``dependencies`` attribute means every input (FMI 2.0)."""
        if unknown.dependencies is None:
            return [v.name for v in md.modelVariables if v.causality == "input"]
        return [d.name for d in unknown.dependencies]

    def exchange(self) -> None:
        """Read every output and set every input, in dependency order."""
        values, vr = self.values, self.vr
        for kind, comp, ref, src in self.order:
            if kind == "get":
                values[(comp, ref)] = self.fmus[comp].getReal([ref])[0]
            elif src is not None:
                self.fmus[comp].setReal([ref], [values[(src[0], vr[src[0]][src[1]])]])

    def initialize(self, start_time: float, stop_time: float) -> None:
        for inst in self.fmus.values():
            inst.setupExperiment(startTime=start_time, stopTime=stop_time)
            inst.enterInitializationMode()
        self.exchange()
        for inst in self.fmus.values():
            inst.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        for inst in self.fmus.values():
            inst.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        self.exchange()

    def read(self, comp: str, names: Sequence[str]) -> list[float]:
        return self.fmus[comp].getReal([self.vr[comp][n] for n in names])
