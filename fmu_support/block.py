"""The helper object every FMU class owns: variable mapping, fast access, checks, FMU state.

:class:`Block` maps FMI variables onto plain Python values:

- parameters from a frozen parameter dataclass (:mod:`fmu_support.paramspec`), one
  FMI scalar per flat name (``K_p[1]``), or one by one; all have variability fixed, so
  a set after ``exitInitializationMode`` raises;
- vector inputs and outputs from (base, description, unit) specs: ``base[1]``, ``base[2]``,
  stored in the lists ``x`` and ``y``;
- the unit of every variable (``units``) and the inputs each output depends on directly
  (``dependencies``), which the build writes into modelDescription.xml
  (``UnitDefinitions``, ``unit`` attributes, ``ModelStructure``);
- ``get_real``/``set_real`` with one precomputed plan per tuple of value references: a
  tuple of outputs is one refresh and a slice (or a list comprehension), a tuple of inputs
  a slice (or a loop) of stores and one notification; any other tuple uses the variables'
  own getters and setters. The project's FMI library passes the same tuple object for the
  same value references, so a repeated call finds its plan by identity;
- the FMU state (:meth:`Block.get_state`, :meth:`Block.set_state`, serialized by
  :mod:`fmu_support.fmu_state`): everything that determines the future, as plain data.

Errors are exceptions with a message that says what was expected: the FMI library turns
every exception of an entry point into ``fmi2Error`` (``fmi3Error``) logged under
``logStatusError`` (fmu_support/native/README.md). A refused ``doStep`` (:func:`refusing`) is
not retried on the same instance: every later ``doStep`` raises until ``SetFMUState``
restores a state saved earlier (stepping continues from that state's time) or ``Reset``
starts again (setup and initialization). ``doStep`` also raises until an
``exitInitializationMode`` has succeeded.

A block knows no FMI version: it declares its variables through the slave's
:class:`FmiVariables` (``slave.FMI_VARIABLES``), the variable classes of the slave's
library: :data:`fmu_support.slave.FMI2` (PythonFMU, FMI 2.0) or
:data:`fmu_support.slave3.FMI3` (PythonFMU3, FMI 3.0). The same block serves both.

Two subclasses implement the exchange rule, each once: :class:`fmu_support.sampled.SampledBlock`
(the control laws and the TDE buffer) and :class:`fmu_support.continuous.ContinuousBlock`
(the plant and the reference). :class:`fmu_support.slave.BlockMethods` hands the slave's FMI
methods to its block.
"""
from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, TypeVar, overload

from fmu_support import fmu_state
from fmu_support.grid import TOLERANCE
from fmu_support.paramspec import flatten

PROJECT = "cable-cosim"
LICENSE = "MIT"

#: (base, description, unit) of a per-joint vector: FMI variables base[1] and base[2]
Specs = Sequence[tuple[str, str, str]]
_isfinite = math.isfinite

B = TypeVar("B", bound="Block")


class FmiVariables(Protocol):
    """The variable classes of one FMI version's slave library, and the names its messages use."""

    #: the floating-point variable type, in messages: "Real" (FMI 2.0), "Float64" (FMI 3.0)
    real: str
    #: the FMI functions that messages name
    exit_initialization_mode: str
    reset: str
    set_fmu_state: str

    def independent(self, getter: Callable[[], float]) -> Any:
        """The independent variable ``time`` (s) of its version, or None (FMI 2.0 has none)."""

    def parameter(self, name: str, integer: bool, description: str, getter: Callable[[], Any],
                  setter: Callable[[Any], None]) -> Any:
        """A parameter with variability fixed: an integer or a floating-point one."""

    def real_input(self, name: str, description: str, getter: Callable[[], float],
                   setter: Callable[[float], None]) -> Any:
        """A continuous floating-point input."""

    def real_output(self, name: str, description: str, getter: Callable[[], float]) -> Any:
        """A continuous floating-point output."""

    def is_real(self, var: Any) -> bool:
        """Whether ``var`` is a floating-point variable."""

    def is_settable(self, var: Any) -> bool:
        """Whether ``var`` is an input or a parameter."""

    def causality(self, var: Any) -> str:
        """The causality of ``var``: "input", "output", "parameter", ..."""


class Slave(Protocol):
    """What a block needs of its slave: PythonFMU's ``Fmi2Slave`` or PythonFMU3's ``Fmi3Slave``, with FMI_VARIABLES."""

    FMI_VARIABLES: FmiVariables
    author: str | None
    license: str | None
    description: str | None
    resources: str | None
    vars: dict[int, Any]

    def register_variable(self, var: Any, nested: bool = ...) -> Any: ...


def _vector(specs: Specs) -> Iterator[tuple[str, str, str, str, int]]:
    for base, description, unit in specs:
        for i in (1, 2):
            yield f"{base}[{i}]", f"{description} (joint {i})", unit, base, i


def _no_plan(*args: Any) -> Any:
    raise TypeError("value references must be a sequence of integers")


def all_finite(values: Sequence[float]) -> bool:
    """Every value finite (a finite sum proves it; an overflowing one is checked value by value).

    The sum starts from 0.0, which keeps it on the float path of ``sum`` from the first value.
    """
    return _isfinite(sum(values, 0.0)) or all(map(_isfinite, values))


def require_finite(names: Sequence[str], values: Sequence[float]) -> None:
    """Raise ValueError naming every input of ``values`` that is not finite."""
    if not all_finite(values):
        bad = [f"{n} = {v!r}" for n, v in zip(names, values) if not _isfinite(v)]
        raise ValueError(f"input {', '.join(bad)} is not allowed: inputs must be finite")


def refusing(do_step: Callable[[B, float, float], bool]) -> Callable[[B, float, float], bool]:
    """Decorator of a block's ``do_step``: an exception refuses the step and every later one.

    The exception is recorded by :meth:`Block.refuse` (from then on :meth:`Block.check_step`
    raises) and propagates to the FMI library, which reports it as ``fmi2Error``. The
    wrapper takes do_step's own two arguments (no argument packing: it runs every step).
    """
    @functools.wraps(do_step)
    def refused(block: B, current_time: float, step_size: float) -> bool:
        try:
            return do_step(block, current_time, step_size)
        except Exception as exc:
            raise block.refuse(exc) from None
    return refused


class Block:
    """The FMI variables of one slave and their fast access; see the module docstring.

    The slave creates its block in its constructor; :class:`fmu_support.slave.BlockMethods`
    hands ``get_real``, ``set_real``, the FMI calls and the FMU state functions to it.
    Subclasses define the exchange rule through :meth:`refresh` (called before outputs are
    read), :meth:`inputs_set` (called after inputs were set, with the indices of the
    outputs that declare one of them), ``exit_initialization_mode`` and ``do_step``.
    """

    #: whether the block has events (FMI 3.0 hasEventMode): its samples are time events
    HAS_EVENTS = False
    MAX_PLANS = 256  # importers exchange a handful of tuples; the plan caches never grow beyond this
    #: attributes (plain values) that :meth:`get_state` saves besides x, y and the parameters
    STATE: tuple[str, ...] = ("error", "initialized", "t", "stop")

    def __init__(self, slave: Slave, description: str | None = None) -> None:
        slave.author = PROJECT
        slave.license = LICENSE
        if description is not None:
            slave.description = description
        self.slave = slave
        self.fmi = slave.FMI_VARIABLES
        self.units: dict[str, str] = {}
        self.dependencies: dict[str, list[str]] = {}
        self.parameters: dict[str, Any] = {}  # values of the parameters added one by one
        self.input_names: list[str] = []
        self.output_names: list[str] = []
        self.x: list[float] = []  # inputs, in registration order
        self.y: list[float] = []  # outputs, in registration order
        self.feeds: list[frozenset[int]] = []  # per output: the indices in x it depends on
        self.error: str | None = None  # the error that refused a step; every later doStep fails
        self.initialized = False  # after a successful exitInitializationMode: parameters are fixed
        self.t = 0.0  # the FMU's time: the start time, then the end of the last step
        self.stop: float | None = None  # the stop time of setupExperiment, None when the host gave none
        self._values: list[dict[str, Any]] = [self.parameters]  # every dict of parameter values
        self._inputs: dict[int, int] = {}  # value reference -> index in x
        self._outputs: dict[int, int] = {}  # value reference -> index in y
        self._get_plans: dict[tuple[int, ...], Callable[[], list[float]]] = {}
        self._set_plans: dict[tuple[int, ...], Callable[[Sequence[float]], None]] = {}
        # the value-reference tuple and plan of the last call (tuple(vrs) is vrs when vrs is a tuple)
        self._get_last: tuple[tuple[int, ...] | None, Callable[..., Any]] = (None, _no_plan)
        self._set_last: tuple[tuple[int, ...] | None, Callable[..., Any]] = (None, _no_plan)
        time = self.fmi.independent(lambda: self.t)
        if time is not None:
            slave.register_variable(time, nested=False)
            self.units["time"] = "s"

    # ------------------------------------------------------------ variables
    def add_parameters(self, defaults: Any) -> dict[str, Any]:
        """One parameter per flat name of the frozen dataclass ``defaults``; returns the live values."""
        values: dict[str, Any] = {}
        self._values.append(values)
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
        fmi = self.fmi

        def setter(v: Any) -> None:
            if self.initialized:
                raise ValueError(f"parameter {name} has variability fixed: it can be set only before "
                                 f"{fmi.exit_initialization_mode} (call {fmi.reset} to change it)")
            values[name] = v

        self.slave.register_variable(fmi.parameter(name, integer, description, lambda: values[name], setter),
                                     nested=False)
        self.units[name] = unit

    def add_inputs(self, specs: Specs) -> None:
        """One continuous Real input per (base, joint), appended to ``x``."""
        for name, description, unit, _, _ in _vector(specs):
            k = len(self.x)
            self.x.append(0.0)
            self.input_names.append(name)
            var = self.fmi.real_input(name, description, functools.partial(self._input, k),
                                      functools.partial(self._set_input, k))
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
            var = self.fmi.real_output(name, description, functools.partial(self._output, k))
            self.slave.register_variable(var, nested=False)
            self.units[name] = unit
            self.dependencies[name] = depends(base, i)
            self.feeds.append(frozenset(self.input_names.index(d) for d in self.dependencies[name]))
            self.output_names.append(name)
            self._outputs[var.value_reference] = k

    def _affected(self, idx: Sequence[int]) -> frozenset[int]:
        """The outputs that depend on one of the inputs ``idx``."""
        s = set(idx)
        return frozenset(j for j, f in enumerate(self.feeds) if f & s)

    def _input(self, k: int) -> float:
        return self.x[k]

    def _set_input(self, k: int, value: float) -> None:
        self._set_inputs((k,), (value,))

    def _output(self, k: int) -> float:
        return self._read((k,))[0]

    def _set_inputs(self, idx: Sequence[int], values: Sequence[float]) -> None:
        for i, v in zip(idx, values):
            self.x[i] = v
        self.inputs_set(self._affected(idx))

    def _read(self, idx: Sequence[int]) -> list[float]:
        self.refresh(idx)
        return [self.y[i] for i in idx]

    # -------------------------------------------------------- exchange rule
    def refresh(self, idx: Sequence[int]) -> None:
        """Make the outputs ``y[idx]`` current before they are read."""

    def inputs_set(self, affected: frozenset[int]) -> None:
        """React to inputs having been set; ``affected``: the outputs that depend on them."""

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        """fmi2SetupExperiment: the FMU's time becomes ``start_time``; ``tolerance`` is not used."""
        self.t = float(start_time)
        self.stop = None if stop_time is None else float(stop_time)

    def exit_initialization_mode(self) -> None:
        """fmi2ExitInitializationMode: build the model from the parameters, fixed from then on (subclasses)."""
        raise NotImplementedError

    def do_step(self, current_time: float, step_size: float) -> bool:
        """fmi2DoStep, fmi3DoStep (subclasses)."""
        raise NotImplementedError

    def event_due(self) -> bool:
        """Whether an event is due at the FMU's time (FMI 3.0 ``eventHandlingNeeded``); a block without events: no."""
        return False

    def update_discrete_states(self) -> float | None:
        """fmi3UpdateDiscreteStates: handle what is due at the FMU's time; the time of the next event, or None."""
        return None

    def tolerance(self, step_size: float) -> float:
        """How far a communication point may be from the FMU's time (rounding of the importer's clock), s."""
        return TOLERANCE * step_size

    def check_step(self, current_time: float, step_size: float) -> None:
        """Raise unless the FMU may step: initialized, no earlier error, a finite step > 0 from its own time."""
        if self.error is not None:
            raise RuntimeError(f"doStep is refused after the error {self.error!r}; "
                               f"recover with {self.fmi.set_fmu_state} (a state saved earlier) or {self.fmi.reset}")
        if not self.initialized:
            raise RuntimeError(f"doStep is refused before {self.fmi.exit_initialization_mode} has succeeded")
        if not (_isfinite(current_time) and _isfinite(step_size) and step_size > 0.0):
            raise ValueError(f"expected a finite currentCommunicationPoint and a finite communicationStepSize > 0, "
                             f"got {current_time!r} s and {step_size!r} s")
        if abs(current_time - self.t) > self.tolerance(step_size):
            raise ValueError(f"currentCommunicationPoint {current_time!r} s is not the FMU's current time "
                             f"{self.t!r} s: a step starts where the previous one ended (or at the time of the "
                             "FMU state set last)")

    def refuse(self, exc: Exception) -> Exception:
        """Remember ``exc`` as the error that refused a step (the first one) and return it, to be raised."""
        if self.error is None:
            self.error = f"{type(exc).__name__}: {exc}"
        return exc

    def check_outputs(self, idx: Sequence[int], values: Sequence[float]) -> None:
        """Raise ArithmeticError naming the outputs ``idx`` whose ``values`` are not finite."""
        bad = [f"{self.output_names[j]} = {v!r}" for j, v in zip(idx, values) if not _isfinite(v)]
        raise ArithmeticError(f"output {', '.join(bad)} is not finite (inputs: "
                              + ", ".join(f"{n} = {v!r}" for n, v in zip(self.input_names, self.x)) + ")")

    # ---------------------------------------------------------- fast access
    def get_real(self, vrs: Sequence[int]) -> list[float]:
        """fmi2GetReal, fmi3GetFloat64."""
        if vrs is self._get_last[0]:  # the FMI library passes the same tuple for the same value references
            return self._get_last[1]()
        key = tuple(vrs)
        plan = self._get_plans.get(key)
        if plan is None:
            plan = self._plan_get(key)
            if len(self._get_plans) < self.MAX_PLANS:
                self._get_plans[key] = plan
        self._get_last = (key, plan)
        return plan()

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        """fmi2SetReal, fmi3SetFloat64."""
        if vrs is self._set_last[0]:
            self._set_last[1](values)
            return
        key = tuple(vrs)
        plan = self._set_plans.get(key)
        if plan is None:
            plan = self._plan_set(key)
            if len(self._set_plans) < self.MAX_PLANS:
                self._set_plans[key] = plan
        self._set_last = (key, plan)
        plan(values)

    def _plan_get(self, key: tuple[int, ...]) -> Callable[[], list[float]]:
        if key and all(vr in self._outputs for vr in key):
            y, refresh, idx = self.y, self.refresh, tuple(self._outputs[vr] for vr in key)
            a, b = idx[0], idx[0] + len(idx)
            if idx == tuple(range(a, b)):  # adjacent outputs, in order: one slice
                def read_slice() -> list[float]:
                    refresh(idx)
                    return y[a:b]
                return read_slice

            def read() -> list[float]:
                refresh(idx)
                return [y[i] for i in idx]
            return read
        getters = [self._real(vr).getter for vr in key]
        return lambda: [g() for g in getters]

    def _real(self, vr: int) -> Any:
        var = self.slave.vars.get(vr)
        if var is None or not self.fmi.is_real(var):
            raise TypeError(f"no {self.fmi.real} variable has valueReference {vr}")
        return var

    def _plan_set(self, key: tuple[int, ...]) -> Callable[[Sequence[float]], None]:
        if key and all(vr in self._inputs for vr in key):
            x, notify, idx = self.x, self.inputs_set, [self._inputs[vr] for vr in key]
            affected = self._affected(idx)
            a, b = idx[0], idx[0] + len(idx)
            if idx == list(range(a, b)):  # adjacent inputs, in order: one slice
                def write_slice(values: Sequence[float]) -> None:
                    if len(values) != b - a:
                        raise ValueError(f"{len(values)} values for {b - a} value references")
                    x[a:b] = values
                    notify(affected)
                return write_slice

            def write(values: Sequence[float]) -> None:
                if len(values) != len(idx):
                    raise ValueError(f"{len(values)} values for {len(idx)} value references")
                for i, v in zip(idx, values):
                    x[i] = v
                notify(affected)
            return write
        setters = []
        for vr in key:
            var = self._real(vr)
            if var.setter is None or not self.fmi.is_settable(var):
                raise TypeError(f"{var.name} (valueReference {vr}) is an {self.fmi.causality(var)}: "
                                "only inputs and parameters can be set")
            setters.append(var.setter)

        def write_each(values: Sequence[float]) -> None:
            if len(values) != len(setters):
                raise ValueError(f"{len(values)} values for {len(setters)} value references")
            for f, v in zip(setters, values):
                f(v)
        return write_each

    # ------------------------------------------------------------ FMU state
    def model_state(self) -> Any:
        """The model's own state as plain data (subclasses)."""
        return None

    def set_model_state(self, state: Any) -> None:
        """Restore :meth:`model_state` (subclasses); the parameters are already restored."""

    def get_state(self) -> dict[str, Any]:
        """fmi2GetFMUstate: everything that determines the future of this block, as plain data (a copy)."""
        return {"x": list(self.x), "y": list(self.y), "parameters": [dict(d) for d in self._values],
                "attributes": {a: copy.deepcopy(getattr(self, a)) for a in self.STATE},
                "model": self.model_state()}

    def set_state(self, state: dict[str, Any]) -> None:
        """fmi2SetFMUstate: restore a state of :meth:`get_state` (which stays valid: it can be set again)."""
        self.x[:] = state["x"]
        self.y[:] = state["y"]
        for values, saved in zip(self._values, state["parameters"], strict=True):
            values.clear()
            values.update(saved)
        for a, v in state["attributes"].items():
            setattr(self, a, copy.deepcopy(v))
        self.set_model_state(state["model"])

    def state_to_bytes(self, state: dict[str, Any]) -> bytes:
        """fmi2SerializeFMUstate: ``state`` with the identity of this FMU's build."""
        return fmu_state.to_bytes(fmu_state.identity(type(self.slave).__name__, self.slave.resources), state)

    def state_from_bytes(self, data: bytes) -> dict[str, Any]:
        """fmi2DeSerializeFMUstate: the state of :meth:`state_to_bytes`; refused from another FMU or build."""
        return fmu_state.from_bytes(fmu_state.identity(type(self.slave).__name__, self.slave.resources), data)


class BlockCall:
    """An FMI method of a slave class that is its block's method ``name``.

    On first use on an instance the block's bound method is stored on the instance, where
    the next lookup (the FMI library looks every call up on the instance) finds it directly:
    a call goes straight to the block, with nothing in between. :mod:`fmu_support.slave`
    and :mod:`fmu_support.slave3` name the FMI methods of each version with it.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.attribute = name

    def __set_name__(self, owner: type, attribute: str) -> None:
        self.attribute = attribute

    @overload
    def __get__(self, slave: None, owner: type | None = None) -> BlockCall: ...

    @overload
    def __get__(self, slave: object, owner: type | None = None) -> Any: ...

    def __get__(self, slave: object | None, owner: type | None = None) -> Any:
        if slave is None:
            return self
        method = getattr(slave.block, self.name)  # type: ignore[attr-defined]
        slave.__dict__[self.attribute] = method
        return method
