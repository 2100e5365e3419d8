"""The FMI methods of an FMU class, handed to the class's block (:class:`BlockMethods`)."""
from __future__ import annotations

from typing import Any, overload

from fmu_support.block import Block


class _BlockCall:
    """An FMI method of the slave that is its block's method ``name``.

    On first use on an instance the block's bound method is stored on the instance, where
    the next lookup (the FMI library looks every call up on the instance) finds it directly:
    a call goes straight to the block, with nothing in between.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.attribute = name

    def __set_name__(self, owner: type, attribute: str) -> None:
        self.attribute = attribute

    @overload
    def __get__(self, slave: None, owner: type | None = None) -> _BlockCall: ...

    @overload
    def __get__(self, slave: BlockMethods, owner: type | None = None) -> Any: ...

    def __get__(self, slave: BlockMethods | None, owner: type | None = None) -> Any:
        if slave is None:
            return self
        method = getattr(slave.block, self.name)
        slave.__dict__[self.attribute] = method
        return method


class BlockMethods:
    """The FMI methods of an FMU class, each its ``self.block``'s method of the same role.

    An FMU class lists it before ``Fmi2Slave`` and defines only ``__init__`` (which creates
    the block) in its own script: ``class Pid(BlockMethods, Fmi2Slave)``. The methods that
    Fmi2Slave defines and this class does not (``enter_initialization_mode``, ``terminate``,
    the Integer, Boolean and String access, logging) are Fmi2Slave's.
    """

    block: Block

    setup_experiment = _BlockCall("setup_experiment")
    exit_initialization_mode = _BlockCall("exit_initialization_mode")
    do_step = _BlockCall("do_step")
    get_real = _BlockCall("get_real")
    set_real = _BlockCall("set_real")
    _get_fmu_state = _BlockCall("get_state")
    _set_fmu_state = _BlockCall("set_state")
    _fmu_state_to_bytes = _BlockCall("state_to_bytes")
    _fmu_state_from_bytes = _BlockCall("state_from_bytes")
