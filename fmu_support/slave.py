"""The helper object every FMU class owns: variable mapping, exchange rule, FMU state.

:class:`Block` maps FMI variables onto plain Python values:

- parameters from a frozen parameter dataclass (:mod:`fmu_support.paramspec`), one
  FMI scalar per flat name (``K_p[1]``), or one by one; all have variability fixed, so
  a set after ``exitInitializationMode`` raises;
- vector inputs and outputs from (base, description, unit) specs: ``base[1]``, ``base[2]``,
  stored in the lists ``x`` and ``y``;
- the unit of every variable (``units``) and the inputs each output depends on directly
  (``dependencies``), which the build writes into modelDescription.xml
  (``UnitDefinitions``, ``unit`` attributes, ``ModelStructure``);
- ``get_real``/``set_real`` with one precomputed plan per block of value references: a block
  of outputs is one refresh and a slice (or a list comprehension), a block of inputs a slice
  (or a loop) of stores and one notification; any other block uses the variables' own getters
  and setters. The project's FMI library passes the same tuple object for the same value
  references, so a repeated block finds its plan by identity;
- the FMU state (:meth:`Block.get_state`, :meth:`Block.set_state`, :func:`state_to_bytes`,
  :func:`state_from_bytes`): everything that determines the future, as plain data.

Errors are exceptions with a message that says what was expected: the FMI library turns
every exception of an entry point into ``fmi2Error`` logged under ``logStatusError``
(fmu_support/native/README.md). After an error the instance is in the FMI error state;
it recovers by ``fmi2SetFMUstate`` with a state saved earlier (stepping continues from that
state's time) or by ``fmi2Reset`` (setup and initialization again). A refused ``doStep`` is
not retried on the same instance: every later ``doStep`` raises until one of the two.

Two subclasses implement the exchange rule, each once: :class:`SampledBlock` (the control
laws and the TDE buffer) and :class:`ContinuousBlock` (the plant and the reference).
"""
from __future__ import annotations

import contextlib
import copy
import json
import math
import pickle
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

from fmu_support.paramspec import flatten

PROJECT = "cable-cosim"
LICENSE = "MIT"
STATE_FORMAT = "cable-cosim FMU state 1"

#: (base, description, unit) of a per-joint vector: FMI variables base[1] and base[2]
Specs = Sequence[tuple[str, str, str]]
_isfinite = math.isfinite
_NONE: frozenset[int] = frozenset()


def _vector(specs: Specs) -> Iterator[tuple[str, str, str, str, int]]:
    for base, description, unit in specs:
        for i in (1, 2):
            yield f"{base}[{i}]", f"{description} (joint {i})", unit, base, i


def _no_plan(*args: Any) -> Any:
    raise TypeError("value references must be a sequence of integers")


def _all_finite(values: Sequence[float]) -> bool:
    """Every value finite (a finite sum proves it; an overflowing one is checked value by value).

    The sum starts from 0.0, which keeps it on the float path of ``sum`` from the first value.
    """
    return _isfinite(sum(values, 0.0)) or all(map(_isfinite, values))


def require_finite(names: Sequence[str], values: Sequence[float]) -> None:
    """Raise ValueError naming every input of ``values`` that is not finite."""
    if not _all_finite(values):
        bad = [f"{n} = {v!r}" for n, v in zip(names, values) if not _isfinite(v)]
        raise ValueError(f"input {', '.join(bad)} is not allowed: inputs must be finite")


class Block:
    """The FMI variables of one slave and their fast access; see the module docstring.

    The slave creates its block in its constructor and delegates ``get_real``,
    ``set_real``, the FMI calls and the FMU state functions to it. Subclasses define
    the exchange rule through :meth:`refresh` (called before outputs are read) and
    :meth:`inputs_set` (called after inputs were set, with the indices of the outputs
    that declare one of them).
    """

    MAX_PLANS = 256  # importers exchange a handful of blocks; the plan caches never grow beyond this
    #: attributes (plain values) that :meth:`get_state` saves besides x, y and the parameters
    STATE: tuple[str, ...] = ("error", "initialized", "t", "stop")

    def __init__(self, slave: Fmi2Slave, description: str | None = None) -> None:
        slave.author = PROJECT
        slave.license = LICENSE
        if description is not None:
            slave.description = description
        self.slave = slave
        # the FMI library looks the entry points up on the instance: the hot ones go straight to the block
        slave.get_real, slave.set_real, slave.do_step = self.get_real, self.set_real, self.do_step  # type: ignore
        self.units: dict[str, str] = {}
        self.dependencies: dict[str, list[str]] = {}
        self.parameters: dict[str, Any] = {}  # values of the parameters added one by one
        self.input_names: list[str] = []
        self.output_names: list[str] = []
        self.x: list[float] = []  # inputs, in registration order
        self.y: list[float] = []  # outputs, in registration order
        self.feeds: list[frozenset[int]] = []  # per output: the indices in x it depends on
        self.error: str | None = None  # the error that refused a call; every later doStep fails
        self.initialized = False  # after exitInitializationMode: parameters are fixed
        self.t = 0.0  # the FMU's time: the start time, then the end of the last step
        self.stop: float | None = None  # the stop time of setupExperiment
        self._values: list[dict[str, Any]] = [self.parameters]  # every dict of parameter values
        self._inputs: dict[int, int] = {}  # value reference -> index in x
        self._outputs: dict[int, int] = {}  # value reference -> index in y
        self._get_plans: dict[tuple[int, ...], Callable[[], list[float]]] = {}
        self._set_plans: dict[tuple[int, ...], Callable[[Sequence[float]], None]] = {}
        # the value-reference tuple and plan of the last call (tuple(vrs) is vrs when vrs is a tuple)
        self._get_last: tuple[tuple[int, ...] | None, Callable[..., Any]] = (None, _no_plan)
        self._set_last: tuple[tuple[int, ...] | None, Callable[..., Any]] = (None, _no_plan)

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
        def setter(v: Any) -> None:
            if self.initialized:
                raise ValueError(f"parameter {name} has variability fixed: it can be set only before "
                                 "fmi2ExitInitializationMode (call fmi2Reset to change it)")
            values[name] = v

        cls = Integer if integer else Real
        self.slave.register_variable(cls(
            name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed, description=description,
            getter=lambda: values[name], setter=setter), nested=False)
        self.units[name] = unit

    def add_inputs(self, specs: Specs) -> None:
        """One continuous Real input per (base, joint), appended to ``x``."""
        for name, description, unit, _, _ in _vector(specs):
            k = len(self.x)
            self.x.append(0.0)
            self.input_names.append(name)
            var = Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                       description=description, getter=lambda k=k: self.x[k],
                       setter=lambda v, k=k: self._set_inputs((k,), (v,)))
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
                       description=description, getter=lambda k=k: self._read((k,))[0])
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

    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        self.t = float(start_time)
        self.stop = None if stop_time is None else float(stop_time)

    def tolerance(self, step_size: float) -> float:
        """How far a communication point may be from the FMU's time (rounding of the importer's clock), s."""
        return CommunicationGrid.TOLERANCE * step_size

    def check_step(self, current_time: float, step_size: float) -> None:
        """Raise unless the FMU may step: no earlier error, a finite step > 0 from its own time."""
        if self.error is not None:
            raise RuntimeError(f"doStep is refused after the error {self.error!r}; "
                               "recover with fmi2SetFMUstate (a state saved earlier) or fmi2Reset")
        if not (_isfinite(current_time) and _isfinite(step_size) and step_size > 0.0):
            raise ValueError(f"expected a finite currentCommunicationPoint and a finite communicationStepSize > 0, "
                             f"got {current_time!r} s and {step_size!r} s")
        if abs(current_time - self.t) > self.tolerance(step_size):
            raise ValueError(f"currentCommunicationPoint {current_time!r} s is not the FMU's current time "
                             f"{self.t!r} s: a step starts where the previous one ended (or at the time of the "
                             "FMU state set last)")

    def refuse(self, exc: Exception) -> Exception:
        """Remember ``exc`` as the error that refused a call (the first one) and return it, to be raised."""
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

    def _real(self, vr: int) -> Real:
        var = self.slave.vars.get(vr)
        if not isinstance(var, Real):
            raise TypeError(f"no Real variable has valueReference {vr}")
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
                for i, v in zip(idx, values):
                    x[i] = v
                notify(affected)
            return write
        setters = []
        for vr in key:
            var = self._real(vr)
            if var.setter is None or var.causality not in (Fmi2Causality.input, Fmi2Causality.parameter):
                raise TypeError(f"{var.name} (valueReference {vr}) is an {var.causality.name}: "
                                "only inputs and parameters can be set")
            setters.append(var.setter)

        def write_each(values: Sequence[float]) -> None:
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
        """Everything that determines the future of this block, as plain data (a copy)."""
        return {"x": list(self.x), "y": list(self.y), "parameters": [dict(d) for d in self._values],
                "attributes": {a: copy.deepcopy(getattr(self, a)) for a in self.STATE},
                "model": self.model_state()}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state of :meth:`get_state` (which stays valid: it can be set again)."""
        self.x[:] = state["x"]
        self.y[:] = state["y"]
        for values, saved in zip(self._values, state["parameters"], strict=True):
            values.clear()
            values.update(saved)
        for a, v in state["attributes"].items():
            setattr(self, a, copy.deepcopy(v))
        self.set_model_state(state["model"])

    def state_identity(self) -> tuple[str, str]:
        """(model identifier, source hash of the build) that a serialized state must carry."""
        source = ""
        if self.slave.resources:
            with contextlib.suppress(OSError, ValueError, KeyError):
                stamp = json.loads((Path(self.slave.resources) / "cable_cosim_build.json").read_text())
                source = str(stamp["source_hash"])
        return type(self.slave).__name__, source

    def state_to_bytes(self, state: dict[str, Any]) -> bytes:
        model, source = self.state_identity()
        return pickle.dumps({"format": STATE_FORMAT, "model": model, "source": source, "state": state})

    def state_from_bytes(self, data: bytes) -> dict[str, Any]:
        model, source = self.state_identity()
        try:
            saved = pickle.loads(data)
            header = (saved["format"], saved["model"], saved["source"])
        except Exception as exc:
            raise ValueError(f"not a serialized FMU state of cable-cosim ({type(exc).__name__}: {exc})") from None
        if header != (STATE_FORMAT, model, source):
            raise ValueError(f"the serialized state is of {header[1]} (format {header[0]!r}, source {header[2]!r}): "
                             f"expected a state of {model} (format {STATE_FORMAT!r}, source {source!r})")
        return saved["state"]


def capture(obj: Any, skip: Sequence[str] = ()) -> dict[str, Any]:
    """The attributes of ``obj`` (instance dict or slots) as plain data, nested objects of the project included."""
    names = list(vars(obj)) if hasattr(obj, "__dict__") else list(type(obj).__slots__)
    out: dict[str, Any] = {}
    for n in names:
        if n in skip:
            continue
        v = getattr(obj, n)
        out[n] = ("object", capture(v)) if _is_project_object(v) else copy.deepcopy(v)
    return out


def restore(obj: Any, state: dict[str, Any]) -> None:
    """Set the attributes that :func:`capture` saved back onto ``obj`` (of the same structure)."""
    for n, v in state.items():
        if isinstance(v, tuple) and len(v) == 2 and v[0] == "object":
            restore(getattr(obj, n), v[1])
        else:
            setattr(obj, n, copy.deepcopy(v))


def _is_project_object(v: Any) -> bool:
    module = type(v).__module__.split(".")[0]
    return module not in ("builtins", "numpy") and (hasattr(v, "__dict__") or hasattr(type(v), "__slots__"))


class BlockMethods:
    """The FMI methods of an FMU class, each handed to the class's ``self.block``.

    An FMU class lists it before ``Fmi2Slave`` and defines only ``__init__`` (which creates
    the block) in its own script: ``class Pid(BlockMethods, Fmi2Slave)``.
    """

    block: Block

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.block.setup_experiment(start_time, stop_time)

    def exit_initialization_mode(self):
        self.block.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        return self.block.do_step(current_time, step_size)

    def get_real(self, vrs):
        return self.block.get_real(vrs)

    def set_real(self, vrs, values):
        self.block.set_real(vrs, values)

    def _get_fmu_state(self):
        return self.block.get_state()

    def _set_fmu_state(self, state):
        self.block.set_state(state)

    def _fmu_state_to_bytes(self, state):
        return self.block.state_to_bytes(state)

    def _fmu_state_from_bytes(self, data):
        return self.block.state_from_bytes(data)


class SampledBlock(Block):
    """Exchange rule of a sampled-data block with sample period h (parameter ``sample_period``).

    Sample k is taken at t_k = t0 + k h (t0: the start time of setupExperiment).

    - Outputs and their dependencies: each output declares the inputs it depends on
      (ModelStructure). After ``doStep(t_k, h)`` every output holds its value of sample k.
      An output moves to the next sample when one of its declared inputs is set (to any
      value, the same included); from then on it is a function of the committed state and
      those inputs. Setting an input that an output does not declare never changes it.
      Reading changes nothing and commits nothing. Before the first doStep every output
      follows the inputs it declares. So a Gauss-Seidel master that sets the inputs at t_k
      and reads gets the outputs of t_k at once, a Jacobi master that reads after the step
      gets them one step later, and a master that reads in the order of the declared
      dependencies gets the Gauss-Seidel values.
    - ``doStep(t, dt)`` must start at the FMU's time (within ``1e-7 h``; after
      ``fmi2SetFMUstate``, the restored state's time). It is one of:

      * a sample step, ``|dt - h| <= 1e-7 h`` from t_k (within ``1e-7 h``): evaluates sample
        k with the inputs present, commits the state; the FMU's time becomes t_{k+1};
      * a step of n sample periods, ``|dt - n h| <= n 1e-7 h`` (n >= 2, e.g. the output
        interval of ``fmpy.simulate_fmu``): samples k to k + n - 1 with the inputs held
        (zero-order hold); the outputs are those of sample k + n - 1;
      * a final short step, ``dt < h - 1e-7 h`` with ``t + dt <= T + 1e-7 h``, T the stop
        time of setupExperiment (an engine's last step clamped at T, down to any size):
        no sample is taken, the outputs keep their values; the FMU's time becomes t + dt.
        A sample step is then allowed only from within ``1e-7 h`` of the next t_k.

      Any other step raises.
    - Inputs must be finite: reading an output that depends on a non-finite input raises,
      and so does a step with any non-finite input. An output that would be
      non-finite raises.

    Subclasses add the variables, call :meth:`reset` at the end of their constructor and
    implement :meth:`build`, :meth:`outputs` and :meth:`commit`.
    """

    #: the block in messages: "differs from the controller's sample_period"
    OWNER = "block"
    STATE = (*Block.STATE, "h", "t0", "samples", "live", "dirty", "pending", "last")

    def __init__(self, slave: Fmi2Slave, description: str | None = None) -> None:
        super().__init__(slave, description)
        self.h = 1e-3
        self.samples = 0  # committed samples: the next is sample k = samples, at t0 + k h
        self.t0 = 0.0
        self.live: frozenset[int] = frozenset()  # outputs that moved to the next sample
        self.dirty = True  # inputs of live outputs were set since the last evaluation
        self.pending = True  # the law has not been evaluated with the inputs present
        self.last: Sequence[float] = []  # the outputs of the last evaluation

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
        self.samples = 0
        self.live = frozenset(range(len(self.y)))
        self.dirty = self.pending = True

    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        super().setup_experiment(start_time, stop_time)
        self.t0 = self.t

    def tolerance(self, step_size: float) -> float:
        return CommunicationGrid.TOLERANCE * self.h

    def inputs_set(self, affected: frozenset[int]) -> None:
        self.pending = True
        if affected:
            live = self.live
            if not live:
                self.live = affected
            elif live is not affected and not affected <= live:
                self.live = live | affected
            self.dirty = True

    def refresh(self, idx: Sequence[int]) -> None:
        if not self.dirty:
            return
        x, live = self.x, self.live
        if not _all_finite(x):
            bad = {i for i, v in enumerate(x) if not _isfinite(v)}
            for j in idx:
                if j in live and self.feeds[j] & bad:
                    names = ", ".join(f"{self.input_names[i]} = {x[i]!r}" for i in sorted(self.feeds[j] & bad))
                    raise ValueError(f"input {names} is not allowed: inputs must be finite "
                                     f"(output {self.output_names[j]} depends on it)")
            live = frozenset(j for j in live if not self.feeds[j] & bad)  # the others stay dirty
        else:
            self.dirty = False
        new = self.outputs()
        self.pending = False
        self.last = new
        if not _all_finite(new):
            for j in idx:
                if j in live and not _isfinite(new[j]):
                    self.check_outputs((j,), (new[j],))
            live = frozenset(j for j in live if _isfinite(new[j]))
            self.dirty = True  # the non-finite ones raise when they are read
        y = self.y
        if len(live) == len(y):
            y[:] = new
        else:
            for j in live:
                y[j] = new[j]

    def exit_initialization_mode(self) -> None:
        self.initialized = True
        try:
            self.reset()
        except Exception as exc:
            raise self.refuse(exc) from None

    def do_step(self, current_time: float, step_size: float) -> bool:
        evaluated = not (self.pending or self.dirty)  # then the inputs and outputs were found finite
        if (evaluated and current_time == self.t and step_size == self.h and self.error is None
                and current_time == self.t0 + self.samples * self.h):
            try:  # the step from the sample instant t_k, its sample evaluated (the common case): commit it
                self.commit()
            except Exception as exc:
                raise self.refuse(exc) from None
            self.samples += 1
            return self._sampled()
        try:
            self.check_step(current_time, step_size)
            if not evaluated:
                require_finite(self.input_names, self.x)
        except Exception as exc:
            raise self.refuse(exc) from None
        h = self.h
        tol = CommunicationGrid.TOLERANCE * h
        n = max(1, round(step_size / h))
        if abs(step_size - n * h) > tol * n:
            if step_size < h and self.stop is not None and current_time + step_size <= self.stop + tol:
                self.t = current_time + step_size  # a final short step: no sample, outputs held
                return True
            raise self.refuse(ValueError(
                f"communication step {step_size!r} s differs from the {self.OWNER}'s sample_period {h!r} s "
                f"(expected a whole number of sample periods within {CommunicationGrid.TOLERANCE:g} relative, or a "
                f"final step shorter than it that ends at or before the stop time {self.stop!r} s)"))
        t_k = self.t0 + self.samples * h
        if abs(current_time - t_k) > tol:
            raise self.refuse(ValueError(
                f"a sample step must start at the sample instant t_k = {t_k!r} s, not at {current_time!r} s: "
                "after a final short step only further short steps up to the stop time are allowed"))
        try:
            for j in range(n):  # n > 1: samples k .. k + n - 1 with the inputs held
                if j or not evaluated:
                    if j or self.pending:
                        self.last = self.outputs()
                    if not _all_finite(self.last):
                        self.check_outputs(range(len(self.y)), self.last)
                self.commit()
                self.samples += 1
        except Exception as exc:
            raise self.refuse(exc) from None
        return self._sampled()

    def _sampled(self) -> bool:
        """After the samples of a step: the outputs hold the last one, the FMU's time is the next t_k."""
        self.y[:] = self.last
        self.t = self.t0 + self.samples * self.h
        self.live = _NONE
        self.dirty = False
        self.pending = True
        return True


class ContinuousBlock(Block):
    """Exchange rule of a continuous-time block on the communication grid: the plant and the reference.

    No direct feedthrough: the outputs are functions of the state and the time only. In
    initialization mode they follow the parameters as they are set (as InitialUnknowns
    declares; while a value is not allowed, those of the last allowed ones); after
    ``setupExperiment(t0)`` they are the values at t0, after ``doStep(t, h)`` those at t + h.
    Inputs are held constant over each communication step (zero-order hold). A step must
    start at the FMU's time (within 1e-7 of the grid's step, see :class:`CommunicationGrid`;
    after ``fmi2SetFMUstate``, the restored state's time); any finite step > 0 is
    integrated, a final short step up to the stop time included. An output that would be
    non-finite raises.

    Subclasses add the variables, call :meth:`build` and :meth:`evaluate` at the end of their
    constructor and implement :meth:`build`, :meth:`evaluate` and :meth:`advance`.
    """

    STATE = (*Block.STATE, "grid_state")

    def __init__(self, slave: Fmi2Slave, description: str | None = None) -> None:
        super().__init__(slave, description)
        self.grid = CommunicationGrid(0.0)

    @property
    def grid_state(self) -> tuple[float, float | None]:
        """(t0, h0) of the communication grid."""
        return self.grid.t0, self.grid.h0

    @grid_state.setter
    def grid_state(self, value: tuple[float, float | None]) -> None:
        self.grid = CommunicationGrid(value[0])
        self.grid.h0 = value[1]

    def build(self) -> None:
        """(Re)create the model from the parameters as set; raise if one is not allowed."""
        raise NotImplementedError

    def evaluate(self) -> None:
        """Set ``y`` to the outputs of the model at ``t``."""
        raise NotImplementedError

    def advance(self, current_time: float, step_size: float) -> None:
        """Advance the model over the communication step, set ``t`` to its end and ``y`` to the outputs there."""
        raise NotImplementedError

    def refresh(self, idx: Sequence[int]) -> None:
        if not self.initialized:
            with contextlib.suppress(Exception):  # a value not allowed is reported by exitInitializationMode
                self.build()
            self.evaluate()

    def tolerance(self, step_size: float) -> float:
        return CommunicationGrid.TOLERANCE * max(step_size, self.grid.h0 or 0.0)

    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        super().setup_experiment(start_time, stop_time)
        self.grid = CommunicationGrid(self.t)
        self.evaluate()

    def exit_initialization_mode(self) -> None:
        self.initialized = True
        try:
            self.build()
            self.evaluate()
        except Exception as exc:
            raise self.refuse(exc) from None

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if not (current_time == self.grid.next and step_size == self.grid.h0 and self.error is None):
                self.check_step(current_time, step_size)  # the grid's next step passes it by construction
            self.advance(current_time, step_size)
            if not _all_finite(self.y):
                self.check_outputs(range(len(self.y)), self.y)
        except Exception as exc:
            raise self.refuse(exc) from None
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
        self.next: float | None = None  # t0 + (k + 1) h0 after the grid's step k, else None
        self._k_next = 0

    def index(self, t: float, h: float) -> int | None:
        """k when the step (t, h) is the grid's step from t0 + k h0 (within the tolerance), else None."""
        if t == self.next and h == self.h0:  # the step after the grid's last one, exactly
            k = self._k_next
        else:
            if self.h0 is None:
                self.h0 = float(h)
            h0 = self.h0
            tol = self.TOLERANCE * h0
            if not (h0 > 0.0 and abs(h - h0) <= tol):
                self.next = None
                return None
            k = round((t - self.t0) / h0)
            if abs(t - (self.t0 + k * h0)) > tol:
                self.next = None
                return None
        self._k_next = k + 1
        self.next = self.t0 + (k + 1) * self.h0
        return k

    def snap(self, t: float, h: float) -> tuple[float, float]:
        if t == self.next and h == self.h0:  # the step after the grid's last one, exactly (index's first case)
            n = self._k_next + 1
            self._k_next = n
            self.next = self.t0 + n * h
            return t, h
        j = self.index(t, h)
        if j is None or self.h0 is None:
            return t, h
        return self.t0 + j * self.h0, self.h0

    def end_of_step(self, t: float, h: float) -> float:
        """The communication point after the step (t, h): t0 + (k + 1) h0 on the grid, else t + h."""
        k = self.index(t, h)
        if k is None or self.h0 is None:
            return t + h
        return self.t0 + (k + 1) * self.h0
