"""The FMI 3.0 side of an FMU class (PythonFMU3): its variable classes and its FMI methods, handed to its block.

An FMU script's class derives from :class:`BlockMethods3` and PythonFMU3's ``Fmi3Slave``
and creates its block, the same block as the FMI 2.0 FMU's::

    class Pid(BlockMethods3, Fmi3Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.block = LawBlock(self, PidLaw)

The methods are PythonFMU3's protocol, which the project's FMI 3.0 library calls
(fmu_support/native/README.md): ``setup_experiment(start_time)`` and
``enter_initialization_mode()`` at ``fmi3EnterInitializationMode``;
``exit_initialization_mode()``; ``do_step(t, h)``, which returns an ``Fmi3StepResult``
whose ``eventHandlingNeeded`` says whether an event is due at the step's end (the library
passes it on only to an importer that uses Event Mode); ``update_discrete_states()``, which
returns the next event time as :class:`DiscreteStatesUpdate`; ``get_float64``,
``set_float64`` and the Int32, Boolean and String access (scalars: one value per value
reference); ``terminate()``; the FMU state functions. The variables are scalars with the
FMI 2.0 FMU's names (``q[1]``), and ``time`` is the independent variable.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Status, Fmi3StepResult, Fmi3Variability, Int32, String

from fmu_support.block import Block, BlockCall

_SETTABLE = (Fmi3Causality.input, Fmi3Causality.parameter)


class Fmi3Variables:
    """PythonFMU3's variable classes for a block (:class:`fmu_support.block.FmiVariables`)."""

    real = "Float64"
    exit_initialization_mode = "fmi3ExitInitializationMode"
    reset = "fmi3Reset"
    set_fmu_state = "fmi3SetFMUState"

    def independent(self, getter: Callable[[], float]) -> Any:
        return Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
                       description="simulation time", unit="s", getter=getter)

    def parameter(self, name: str, integer: bool, description: str, getter: Callable[[], Any],
                  setter: Callable[[Any], None]) -> Any:
        cls = Int32 if integer else Float64
        return cls(name, causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed,
                   description=description, getter=getter, setter=setter)

    def real_input(self, name: str, description: str, getter: Callable[[], float],
                   setter: Callable[[float], None]) -> Any:
        return Float64(name, causality=Fmi3Causality.input, variability=Fmi3Variability.continuous,
                       description=description, getter=getter, setter=setter)

    def real_output(self, name: str, description: str, getter: Callable[[], float]) -> Any:
        return Float64(name, causality=Fmi3Causality.output, variability=Fmi3Variability.continuous,
                       description=description, getter=getter)

    def is_real(self, var: Any) -> bool:
        return isinstance(var, Float64)

    def is_settable(self, var: Any) -> bool:
        return var.causality in _SETTABLE

    def causality(self, var: Any) -> str:
        return str(var.causality.name)


FMI3 = Fmi3Variables()

#: what do_step returns: the step is done; with an event due at its end (a sample instant reached)
STEP_DONE = Fmi3StepResult()
STEP_DONE_EVENT_DUE = Fmi3StepResult(eventHandlingNeeded=True)
STEP_REFUSED = Fmi3StepResult(status=Fmi3Status.error)


@dataclasses.dataclass(frozen=True)
class DiscreteStatesUpdate:
    """What ``update_discrete_states`` returns, with the names of ``fmi3UpdateDiscreteStates``'s outputs."""

    nextEventTimeDefined: bool = False
    nextEventTime: float = 0.0
    discreteStatesNeedUpdate: bool = False
    terminateSimulation: bool = False


class BlockMethods3:
    """The FMI 3.0 methods of an FMU class, each handed to its ``self.block`` (module docstring).

    An FMU class lists it before ``Fmi3Slave`` and defines only ``__init__`` (which creates the
    block) in its own script: ``class Pid(BlockMethods3, Fmi3Slave)``. ``enter_initialization_mode``
    and ``terminate`` are Fmi3Slave's (they do nothing).
    """

    FMI_VARIABLES = FMI3
    block: Block
    vars: dict[int, Any]

    setup_experiment = BlockCall("setup_experiment")
    exit_initialization_mode = BlockCall("exit_initialization_mode")
    get_float64 = BlockCall("get_real")
    set_float64 = BlockCall("set_real")
    _get_fmu_state = BlockCall("get_state")
    _set_fmu_state = BlockCall("set_state")
    _fmu_state_to_bytes = BlockCall("state_to_bytes")
    _fmu_state_from_bytes = BlockCall("state_from_bytes")

    def do_step(self, current_time: float, step_size: float) -> Fmi3StepResult:
        block = self.block
        if not block.do_step(current_time, step_size):
            return STEP_REFUSED
        return STEP_DONE_EVENT_DUE if block.event_due() else STEP_DONE

    def update_discrete_states(self) -> DiscreteStatesUpdate:
        t = self.block.update_discrete_states()
        return DiscreteStatesUpdate(t is not None, 0.0 if t is None else t)

    # ------------------------------------------------- Int32, Boolean, String
    def _variables(self, vrs: Sequence[int], cls: type, kind: str) -> list[Any]:
        found = []
        for vr in vrs:
            var = self.vars.get(vr)
            if not isinstance(var, cls):
                raise TypeError(f"no {kind} variable has valueReference {vr}")
            found.append(var)
        return found

    def _set(self, vrs: Sequence[int], values: Sequence[Any], cls: type, kind: str) -> None:
        found = self._variables(vrs, cls, kind)
        if len(values) != len(found):
            raise ValueError(f"{len(values)} values for {len(found)} value references")
        for var in found:
            if var.setter is None or var.causality not in _SETTABLE:
                raise TypeError(f"{var.name} (valueReference {var.value_reference}) is an {var.causality.name}: "
                                "only inputs and parameters can be set")
        for var, value in zip(found, values):
            var.setter(value)

    def get_int32(self, vrs: Sequence[int]) -> list[int]:
        return [int(v.getter()) for v in self._variables(vrs, Int32, "Int32")]

    def set_int32(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        self._set(vrs, values, Int32, "Int32")

    def get_boolean(self, vrs: Sequence[int]) -> list[bool]:
        return [bool(v.getter()) for v in self._variables(vrs, Boolean, "Boolean")]

    def set_boolean(self, vrs: Sequence[int], values: Sequence[bool]) -> None:
        self._set(vrs, values, Boolean, "Boolean")

    def get_string(self, vrs: Sequence[int]) -> list[str]:
        return [str(v.getter()) for v in self._variables(vrs, String, "String")]

    def set_string(self, vrs: Sequence[int], values: Sequence[str]) -> None:
        self._set(vrs, values, String, "String")
