"""Shared PythonFMU glue for the project's FMU wrappers (plant and controllers).

The wrappers only map FMI variables onto the FMI-free math; this module holds
the mapping machinery so that each wrapper stays a few lines:

- parameters are registered from a frozen parameter dataclass (paramspec),
  one FMI scalar per flat name (``K_p[1]``), with its description;
- vector inputs/outputs are registered from (base, description, unit) specs;
- every variable's unit and every output's direct dependencies are recorded on
  the slave (``fmi_units``, ``fmi_dependencies``) so that the build can write
  ``UnitDefinitions``, ``unit`` attributes and a truthful ``ModelStructure``
  (PythonFMU 0.7.0 cannot express them);
- errors are logged with an explicit category (PythonFMU's own exception path
  logs with a NULL category, which crashes some hosts) and turned into an
  error status instead of an exception escaping into the C layer.

PythonFMU's C loader finds the slave class with the regular expression
``^class (\\w+)\\(\\s*Fmi2Slave\\s*\\)\\s*:``: every wrapper must therefore
derive *directly* from ``Fmi2Slave``; shared behaviour is provided by the
functions here, not by a common base class.
"""
from __future__ import annotations

import math
import traceback
from collections.abc import Callable, Sequence
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from fmu_support.paramspec import flatten

PROJECT = "cable-cosim"
LICENSE = "MIT"


def init_support(slave: Fmi2Slave) -> None:
    slave.author = PROJECT
    slave.license = LICENSE
    slave.fmi_units = {}
    slave.fmi_dependencies = {}
    slave.fmi_error = None


def register_parameters(slave: Fmi2Slave, defaults: Any) -> dict[str, float | int]:
    """Register every flat parameter of ``defaults``; returns the live value dict."""
    values: dict[str, float | int] = {}
    for p in flatten(defaults):
        values[p.name] = p.value
        cls = Integer if p.is_integer else Real
        slave.register_variable(cls(
            p.name,
            causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
            description=f"{p.description}; allowed: {p.allowed}",
            getter=lambda n=p.name: values[n],
            setter=lambda v, n=p.name: values.__setitem__(n, v),
        ), nested=False)
        slave.fmi_units[p.name] = p.unit
    return values


def register_scalar_parameter(slave: Fmi2Slave, values: dict, name: str, default: float, description: str,
                              unit: str) -> None:
    values[name] = default
    slave.register_variable(Real(
        name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed, description=description,
        getter=lambda: values[name], setter=lambda v: values.__setitem__(name, v)), nested=False)
    slave.fmi_units[name] = unit


def register_inputs(slave: Fmi2Slave, specs: Sequence[tuple[str, str, str]], store: list,
                    on_set: Callable[[], None] | None = None, start: Sequence[float] | None = None) -> None:
    """One continuous Real input per (base, joint); values land in ``store``."""
    k = 0
    for base, description, unit in specs:
        for i in (1, 2):
            name = f"{base}[{i}]"
            if on_set is None:
                setter = (lambda v, k=k: store.__setitem__(k, v))
            else:
                def setter(v, k=k):
                    store[k] = v
                    on_set()
            var = Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                       description=f"{description} (joint {i})", getter=lambda k=k: store[k], setter=setter)
            slave.register_variable(var, nested=False)
            slave.fmi_units[name] = unit
            _fast_table(slave, "inputs")[var.value_reference] = (store, k, on_set)
            k += 1


def register_outputs(slave: Fmi2Slave, specs: Sequence[tuple[str, str, str]], getter: Callable[[int], float],
                     depends: Callable[[str, int], list[str]], values: list | None = None,
                     refresh: Callable[[], None] | None = None) -> None:
    """One Real output per (base, joint); ``getter(k)`` returns the k-th value.

    ``depends(base, joint)`` lists the inputs the output depends on directly
    (for ModelStructure/Outputs); an empty list means no direct feedthrough.
    If the outputs are the list ``values`` (made current by ``refresh()``, when
    given), :func:`install_fast_access` reads a block of them with one refresh.
    ``getter(k)`` must then be ``refresh()`` followed by ``values[k]``.
    """
    k = 0
    for base, description, unit in specs:
        for i in (1, 2):
            name = f"{base}[{i}]"
            var = Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                       description=f"{description} (joint {i})", getter=lambda k=k: getter(k))
            slave.register_variable(var, nested=False)
            slave.fmi_units[name] = unit
            slave.fmi_dependencies[name] = depends(base, i)
            if values is not None:
                _fast_table(slave, "outputs")[var.value_reference] = (values, k, refresh)
            k += 1


def _fast_table(slave: Fmi2Slave, kind: str) -> dict:
    tables = slave.__dict__.setdefault("_fast_tables", {"inputs": {}, "outputs": {}})
    return tables[kind]


def install_fast_access(slave: Fmi2Slave) -> None:
    """Replace PythonFMU's per-variable get_real/set_real loops by precomputed plans.

    PythonFMU's default looks each variable up, checks its type and calls its
    getter (or setter) in a Python loop; at 1 ms steps that bookkeeping costs
    about as much as the model. An importer exchanges the same blocks of value
    references every step, so each distinct block gets a plan once: a block of
    outputs from one values list is one refresh and a list comprehension, a
    block of inputs into one store is a loop of stores and one on_set call;
    any other block uses the variables' own getters and setters. Call this at
    the end of the wrapper's constructor, once every variable is registered.
    A value reference that is not a Real still raises TypeError.
    """
    getters = {vr: v.getter for vr, v in slave.vars.items() if isinstance(v, Real)}
    setters = {vr: v.setter for vr, v in slave.vars.items() if isinstance(v, Real) and v.setter is not None}
    fast_in = _fast_table(slave, "inputs")
    fast_out = _fast_table(slave, "outputs")
    get_plans: dict[tuple, Callable] = {}
    set_plans: dict[tuple, Callable] = {}
    max_plans = 256  # importers use a handful of blocks; never let the caches grow without bound

    def plan_get(key):
        groups = {(id(fast_out[vr][0]), id(fast_out[vr][2])) for vr in key if vr in fast_out}
        if key and len(groups) == 1 and all(vr in fast_out for vr in key):
            values, _, refresh = fast_out[key[0]]
            idx = [fast_out[vr][1] for vr in key]
            if refresh is None:
                return lambda: [values[i] for i in idx]

            def run():
                refresh()
                return [values[i] for i in idx]
            return run
        try:
            gs = [getters[vr] for vr in key]
        except KeyError as exc:
            raise TypeError(f"variable with valueReference={exc.args[0]} is not a Real") from None
        return lambda: [g() for g in gs]

    def plan_set(key):
        groups = {(id(fast_in[vr][0]), id(fast_in[vr][2])) for vr in key if vr in fast_in}
        if key and len(groups) == 1 and all(vr in fast_in for vr in key):
            store, _, on_set = fast_in[key[0]]
            idx = [fast_in[vr][1] for vr in key]

            def run(values):
                for i, v in zip(idx, values):
                    store[i] = v
                if on_set is not None:
                    on_set()
            return run
        try:
            ss = [setters[vr] for vr in key]
        except KeyError as exc:
            raise TypeError(f"variable with valueReference={exc.args[0]} is not a settable Real") from None

        def run_generic(values):
            for f, v in zip(ss, values):
                f(v)
        return run_generic

    def get_real(vrs):
        key = tuple(vrs)
        plan = get_plans.get(key)
        if plan is None:
            plan = plan_get(key)
            if len(get_plans) < max_plans:
                get_plans[key] = plan
        return plan()

    def set_real(vrs, values):
        key = tuple(vrs)
        plan = set_plans.get(key)
        if plan is None:
            plan = plan_set(key)
            if len(set_plans) < max_plans:
                set_plans[key] = plan
        plan(values)

    slave.get_real = get_real
    slave.set_real = set_real


class CommunicationGrid:
    """The fixed-step grid t0 + k h0 of a run, recovered from an importer's communication points.

    ``t0`` is the start time, ``h0`` the first step size. :meth:`snap` returns
    (t0 + k h0, h0) for a step (t, h) whose start and size are within 1e-7 h0 of the grid
    (rounding of the importer's time bookkeeping), else (t, h) unchanged (a genuinely
    variable step).
    """

    TOLERANCE = 1e-7  # in steps: far above rounding errors, far below any real offset

    def __init__(self, start_time: float = 0.0) -> None:
        self.t0 = float(start_time)
        self.h0: float | None = None

    def index(self, t: float, h: float) -> int | None:
        """k when the step (t, h) is the grid's step from t0 + k h0 (within the tolerance), else None."""
        if self.h0 is None:
            self.h0 = float(h)
        h0 = self.h0
        tol = self.TOLERANCE * h0
        if h0 > 0.0 and abs(h - h0) <= tol:
            k = round((t - self.t0) / h0)
            if abs(t - (self.t0 + k * h0)) <= tol:
                return k
        return None

    def snap(self, t: float, h: float) -> tuple[float, float]:
        k = self.index(t, h)
        return (t, h) if k is None else (self.t0 + k * self.h0, self.h0)

    def end_of_step(self, t: float, h: float) -> float:
        """The communication point after the step (t, h): t0 + (k + 1) h0 on the grid, else t + h."""
        k = self.index(t, h)
        return t + h if k is None else self.t0 + (k + 1) * self.h0


def step_matches(slave: Fmi2Slave, step_size: float, sample_period: float, owner: str) -> bool:
    """True if a sampled-data FMU's communication step equals its sample period; else report it."""
    if math.isclose(step_size, sample_period, rel_tol=1e-9, abs_tol=0.0):
        return True
    return report_error(slave, "doStep", ValueError(
        f"communication step {step_size!r} s differs from the {owner}'s sample_period {sample_period!r} s"))


def report_error(slave: Fmi2Slave, where: str, exc: BaseException) -> bool:
    """Log ``exc`` with the error category, remember it, and return False (error status)."""
    msg = f"{slave.instance_name}: {where}: {type(exc).__name__}: {exc}"
    slave.fmi_error = msg
    slave.log(msg, Fmi2Status.error, "logStatusError")
    detail = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=4))
    slave.log(detail, Fmi2Status.error, "logStatusError")
    return False
