"""The helper object every FMU class owns: variable mapping and exchange rule.

:class:`Block` maps FMI variables onto plain Python values:

- parameters from a frozen parameter dataclass (:mod:`fmu_support.paramspec`), one
  FMI scalar per flat name (``K_p[1]``), or one by one;
- vector inputs and outputs from (base, description, unit) specs: ``base[1]``, ``base[2]``,
  stored in the lists ``x`` and ``y``;
- the unit of every variable (``units``) and the inputs each output depends on directly
  (``dependencies``), which the build writes into modelDescription.xml
  (``UnitDefinitions``, ``unit`` attributes, ``ModelStructure``);
- ``get_real``/``set_real`` with one precomputed plan per block of value references: a block
  of outputs is one refresh and a list comprehension, a block of inputs a loop of stores and
  one notification; any other block uses the variables' own getters and setters;
- errors logged with the error category and turned into an error status (PythonFMU's own
  exception path logs with a NULL category, which crashes some hosts).

Two subclasses implement the exchange rule, each once: :class:`SampledBlock` (the control
laws and the TDE buffer) and :class:`ContinuousBlock` (the plant and the reference).
"""
from __future__ import annotations

import contextlib
import math
import traceback
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from fmu_support.paramspec import flatten

PROJECT = "cable-cosim"
LICENSE = "MIT"

#: (base, description, unit) of a per-joint vector: FMI variables base[1] and base[2]
Specs = Sequence[tuple[str, str, str]]


def _vector(specs: Specs) -> Iterator[tuple[str, str, str, str, int]]:
    for base, description, unit in specs:
        for i in (1, 2):
            yield f"{base}[{i}]", f"{description} (joint {i})", unit, base, i


def require_finite(names: Sequence[str], values: Sequence[float]) -> None:
    """Raise ValueError naming every input of ``values`` that is not finite."""
    if not all(map(math.isfinite, values)):
        bad = [f"{n} = {v!r}" for n, v in zip(names, values) if not math.isfinite(v)]
        raise ValueError(f"input {', '.join(bad)} is not allowed: inputs must be finite")


class Block:
    """The FMI variables of one slave and their fast access; see the module docstring.

    The slave creates its block in its constructor and delegates ``get_real`` and
    ``set_real`` to it. Subclasses define the exchange rule through :meth:`refresh` (called
    before outputs are read) and :meth:`inputs_set` (called after inputs were set).
    """

    MAX_PLANS = 256  # importers exchange a handful of blocks; the plan caches never grow beyond this

    def __init__(self, slave: Fmi2Slave, description: str | None = None) -> None:
        slave.author = PROJECT
        slave.license = LICENSE
        if description is not None:
            slave.description = description
        self.slave = slave
        self.units: dict[str, str] = {}
        self.dependencies: dict[str, list[str]] = {}
        self.parameters: dict[str, Any] = {}  # values of the parameters added one by one
        self.input_names: list[str] = []
        self.x: list[float] = []  # inputs, in registration order
        self.y: list[float] = []  # outputs, in registration order
        self.error: str | None = None  # the first error reported; every later doStep fails
        self._inputs: dict[int, int] = {}  # value reference -> index in x
        self._outputs: dict[int, int] = {}  # value reference -> index in y
        self._get_plans: dict[tuple[int, ...], Callable[[], list[float]]] = {}
        self._set_plans: dict[tuple[int, ...], Callable[[Sequence[float]], None]] = {}

    # ------------------------------------------------------------ variables
    def add_parameters(self, defaults: Any) -> dict[str, Any]:
        """One parameter per flat name of the frozen dataclass ``defaults``; returns the live values."""
        values: dict[str, Any] = {}
        for p in flatten(defaults):
            values[p.name] = p.value
            self._add_parameter(values, p.name, p.is_integer, f"{p.description}; allowed: {p.allowed}", p.unit)
        return values

    def add_parameter(self, name: str, default: float | int, description: str, unit: str) -> None:
        """One parameter kept in ``parameters[name]``: an Integer if ``default`` is an int, else a Real."""
        self.parameters[name] = default
        self._add_parameter(self.parameters, name, isinstance(default, int), description, unit)

    def _add_parameter(self, values: dict[str, Any], name: str, integer: bool, description: str,
                       unit: str) -> None:
        cls = Integer if integer else Real
        self.slave.register_variable(cls(
            name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed, description=description,
            getter=lambda: values[name], setter=lambda v: values.__setitem__(name, v)), nested=False)
        self.units[name] = unit

    def add_inputs(self, specs: Specs) -> None:
        """One continuous Real input per (base, joint), appended to ``x``."""
        for name, description, unit, _, _ in _vector(specs):
            k = len(self.x)
            self.x.append(0.0)
            self.input_names.append(name)
            var = Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                       description=description, getter=lambda k=k: self.x[k],
                       setter=lambda v, k=k: self._set_input(k, v))
            self.slave.register_variable(var, nested=False)
            self.units[name] = unit
            self._inputs[var.value_reference] = k

    def add_outputs(self, specs: Specs, depends: Callable[[str, int], list[str]]) -> None:
        """One continuous Real output per (base, joint), appended to ``y``.

        ``depends(base, joint)`` lists the inputs the output depends on directly
        (ModelStructure/Outputs); an empty list means no direct feedthrough.
        """
        for name, description, unit, base, i in _vector(specs):
            k = len(self.y)
            self.y.append(0.0)
            var = Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                       description=description, getter=lambda k=k: self._get_output(k))
            self.slave.register_variable(var, nested=False)
            self.units[name] = unit
            self.dependencies[name] = depends(base, i)
            self._outputs[var.value_reference] = k

    def _set_input(self, k: int, value: float) -> None:
        self.x[k] = value
        self.inputs_set()

    def _get_output(self, k: int) -> float:
        self.refresh()
        return self.y[k]

    # -------------------------------------------------------- exchange rule
    def refresh(self) -> None:
        """Make ``y`` current before outputs are read."""

    def inputs_set(self) -> None:
        """React to inputs having been set."""

    # ---------------------------------------------------------- fast access
    def get_real(self, vrs: Sequence[int]) -> list[float]:
        key = tuple(vrs)
        plan = self._get_plans.get(key)
        if plan is None:
            plan = self._plan_get(key)
            if len(self._get_plans) < self.MAX_PLANS:
                self._get_plans[key] = plan
        return plan()

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        key = tuple(vrs)
        plan = self._set_plans.get(key)
        if plan is None:
            plan = self._plan_set(key)
            if len(self._set_plans) < self.MAX_PLANS:
                self._set_plans[key] = plan
        plan(values)

    def _plan_get(self, key: tuple[int, ...]) -> Callable[[], list[float]]:
        if key and all(vr in self._outputs for vr in key):
            y, refresh, idx = self.y, self.refresh, [self._outputs[vr] for vr in key]

            def read() -> list[float]:
                refresh()
                return [y[i] for i in idx]
            return read
        getters = []
        for vr in key:
            var = self.slave.vars.get(vr)
            if not isinstance(var, Real):
                raise TypeError(f"variable with valueReference={vr} is not a Real")
            getters.append(var.getter)
        return lambda: [g() for g in getters]

    def _plan_set(self, key: tuple[int, ...]) -> Callable[[Sequence[float]], None]:
        if key and all(vr in self._inputs for vr in key):
            x, notify, idx = self.x, self.inputs_set, [self._inputs[vr] for vr in key]

            def write(values: Sequence[float]) -> None:
                for i, v in zip(idx, values):
                    x[i] = v
                notify()
            return write
        setters = []
        for vr in key:
            var = self.slave.vars.get(vr)
            if not isinstance(var, Real) or var.setter is None:
                raise TypeError(f"variable with valueReference={vr} is not a settable Real")
            setters.append(var.setter)

        def write_each(values: Sequence[float]) -> None:
            for f, v in zip(setters, values):
                f(v)
        return write_each

    # --------------------------------------------------------------- errors
    def fail(self, where: str, exc: BaseException) -> bool:
        """Log ``exc`` with the error category, remember it, and return False (the error status)."""
        slave = self.slave
        msg = f"{slave.instance_name}: {where}: {type(exc).__name__}: {exc}"
        self.error = msg
        slave.log(msg, Fmi2Status.error, "logStatusError")
        detail = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=4))
        slave.log(detail, Fmi2Status.error, "logStatusError")
        return False


class SampledBlock(Block):
    """Exchange rule of a sampled-data block with sample period h (parameter ``sample_period``).

    - The outputs are a function of the committed state and the current inputs. Reading an
      output after inputs were set evaluates the current sample (direct feedthrough, as
      ModelStructure declares); reading again changes nothing and commits nothing.
    - ``doStep(t_k, h)`` evaluates the sample if it was not evaluated since the inputs were
      set, then commits the state to t_{k+1}. The outputs keep the values of t_k (held over
      the step) until new inputs are set: a Gauss-Seidel master that sets the inputs at t_k
      and reads gets the outputs of t_k at once, a Jacobi master that reads after the step
      gets them one step later.
    - The communication step must equal ``sample_period``.
    - Inputs must be finite. With ``CHECK_ON_READ`` (the control laws) the evaluation rejects
      a non-finite input; otherwise (the TDE buffer) doStep rejects it before the sample is
      taken, and reads pass it through.

    Subclasses add the variables, call :meth:`reset` at the end of their constructor and
    implement :meth:`build`, :meth:`outputs` and :meth:`commit`.
    """

    #: the block in messages: "differs from the controller's sample_period"
    OWNER = "block"
    #: what an evaluation error names: "evaluating the control law"
    EVALUATING = "evaluating the block"
    CHECK_ON_READ = True

    def __init__(self, slave: Fmi2Slave, description: str | None = None) -> None:
        super().__init__(slave, description)
        self.h = 1e-3
        self.dirty = True  # the inputs changed since the outputs were last evaluated
        self.pending = True  # the current sample has not been evaluated yet

    def add_sample_period(self, description: str) -> None:
        self.add_parameter("sample_period", 1e-3, description, "s")

    def build(self) -> None:
        """(Re)create the state from the parameters as set; raise if one is not allowed."""
        raise NotImplementedError

    def outputs(self) -> Sequence[float]:
        """The outputs of the current sample, from the committed state and ``x``; changes no state."""
        raise NotImplementedError

    def commit(self) -> None:
        """Advance the state by one sample, with the inputs of the last evaluation."""
        raise NotImplementedError

    def reset(self) -> None:
        """Build the state from the parameters as set; the next sample is the first."""
        self.build()
        self.h = float(self.parameters["sample_period"])
        self.dirty = self.pending = True

    def refresh(self) -> None:
        if self.dirty:
            self.evaluate()

    def inputs_set(self) -> None:
        self.dirty = self.pending = True

    def evaluate(self) -> None:
        if self.error is not None:
            return
        try:
            if self.CHECK_ON_READ:
                require_finite(self.input_names, self.x)
            self.y[:] = self.outputs()
        except Exception as exc:
            self.fail(self.EVALUATING, exc)
        self.dirty = self.pending = False

    def exit_initialization_mode(self) -> None:
        try:
            self.reset()
        except Exception as exc:  # reported through the FMI logger; doStep then fails
            self.fail("exitInitializationMode", exc)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.error is not None:
            return False
        if not math.isclose(step_size, self.h, rel_tol=1e-9, abs_tol=0.0):
            return self.fail("doStep", ValueError(
                f"communication step {step_size!r} s differs from the {self.OWNER}'s sample_period {self.h!r} s"))
        try:
            if not self.CHECK_ON_READ:
                require_finite(self.input_names, self.x)
            if self.pending:
                self.evaluate()
                if self.error is not None:
                    return False
            self.commit()
        except Exception as exc:
            return self.fail(f"doStep at t = {current_time!r} s", exc)
        self.dirty = False
        self.pending = True
        return True


class ContinuousBlock(Block):
    """Exchange rule of a continuous-time block on the communication grid: the plant and the reference.

    No direct feedthrough: the outputs are functions of the state and the time only. In
    initialization mode they follow the parameters as they are set (as InitialUnknowns
    declares; while a value is not allowed, those of the last allowed ones); after
    ``setupExperiment(t0)`` they are the values at t0, after ``doStep(t, h)`` those at t + h.
    Inputs are held constant over each communication step (zero-order hold).

    Subclasses add the variables, call :meth:`build` and :meth:`evaluate` at the end of their
    constructor and implement :meth:`build`, :meth:`evaluate` and :meth:`advance`.
    """

    def __init__(self, slave: Fmi2Slave, description: str | None = None) -> None:
        super().__init__(slave, description)
        self.t = 0.0
        self.grid = CommunicationGrid(0.0)
        self.initializing = True  # until exitInitializationMode

    def build(self) -> None:
        """(Re)create the model from the parameters as set; raise if one is not allowed."""
        raise NotImplementedError

    def evaluate(self) -> None:
        """Set ``y`` to the outputs of the model at ``t``."""
        raise NotImplementedError

    def advance(self, current_time: float, step_size: float) -> None:
        """Advance the model over the communication step and set ``t`` to its end."""
        raise NotImplementedError

    def refresh(self) -> None:
        if self.initializing:
            with contextlib.suppress(Exception):  # a value not allowed is reported by exitInitializationMode
                self.build()
            self.evaluate()

    def setup_experiment(self, start_time: float) -> None:
        self.t = float(start_time)
        self.grid = CommunicationGrid(self.t)
        self.evaluate()

    def exit_initialization_mode(self) -> None:
        self.initializing = False
        try:
            self.build()
            self.evaluate()
        except Exception as exc:  # reported through the FMI logger; doStep then fails
            self.fail("exitInitializationMode", exc)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.error is not None:
            return False
        try:
            self.advance(current_time, step_size)
            self.evaluate()
        except Exception as exc:
            return self.fail(f"doStep at t = {current_time!r} s", exc)
        return True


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
        if k is None or self.h0 is None:
            return t, h
        return self.t0 + k * self.h0, self.h0

    def end_of_step(self, t: float, h: float) -> float:
        """The communication point after the step (t, h): t0 + (k + 1) h0 on the grid, else t + h."""
        k = self.index(t, h)
        if k is None or self.h0 is None:
            return t + h
        return self.t0 + (k + 1) * self.h0
