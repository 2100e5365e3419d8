"""The FMI 2.0 side of an FMU class (PythonFMU): its variable classes and its FMI methods, handed to its block."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Variability, Integer, Real

from fmu_support.block import Block, BlockCall


class Fmi2Variables:
    """PythonFMU's variable classes for a block (:class:`fmu_support.block.FmiVariables`)."""

    real = "Real"
    exit_initialization_mode = "fmi2ExitInitializationMode"
    reset = "fmi2Reset"
    set_fmu_state = "fmi2SetFMUstate"

    def independent(self, getter: Callable[[], float]) -> Any:
        return None

    def parameter(self, name: str, integer: bool, description: str, getter: Callable[[], Any],
                  setter: Callable[[Any], None]) -> Any:
        cls = Integer if integer else Real
        return cls(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                   description=description, getter=getter, setter=setter)

    def real_input(self, name: str, description: str, getter: Callable[[], float],
                   setter: Callable[[float], None]) -> Any:
        return Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                    description=description, getter=getter, setter=setter)

    def real_output(self, name: str, description: str, getter: Callable[[], float]) -> Any:
        return Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                    description=description, getter=getter)

    def is_real(self, var: Any) -> bool:
        return isinstance(var, Real)

    def is_settable(self, var: Any) -> bool:
        return var.causality in (Fmi2Causality.input, Fmi2Causality.parameter)

    def causality(self, var: Any) -> str:
        return str(var.causality.name)


FMI2 = Fmi2Variables()


class BlockMethods:
    """The FMI 2.0 methods of an FMU class, each its ``self.block``'s method of the same role.

    An FMU class lists it before ``Fmi2Slave`` and defines only ``__init__`` (which creates
    the block) in its own script: ``class Pid(BlockMethods, Fmi2Slave)``. The methods that
    Fmi2Slave defines and this class does not (``enter_initialization_mode``, ``terminate``,
    the Integer, Boolean and String access, logging) are Fmi2Slave's.
    """

    FMI_VARIABLES = FMI2
    block: Block

    setup_experiment = BlockCall("setup_experiment")
    exit_initialization_mode = BlockCall("exit_initialization_mode")
    do_step = BlockCall("do_step")
    get_real = BlockCall("get_real")
    set_real = BlockCall("set_real")
    _get_fmu_state = BlockCall("get_state")
    _set_fmu_state = BlockCall("set_state")
    _fmu_state_to_bytes = BlockCall("state_to_bytes")
    _fmu_state_from_bytes = BlockCall("state_from_bytes")
