"""A thin layer over fmpy's FMU3Slave for a fixed-step co-simulation loop: the FMI 3.0 side of :mod:`master.fmi`.

:class:`FmuInstance3` and :class:`RealPort3` have the interface of ``FmuInstance`` and ``RealPort``,
so the couplings of :mod:`master.coupling` run FMI 3.0 FMUs as they run FMI 2.0 ones, and give
the same numbers.

FMI 3.0 forbids reading after setting without a step in Step Mode, which Gauss-Seidel and the
dependency order do on a controller (its torque depends on the inputs just set). Its way is
Event Mode: an FMU that declares ``hasEventMode`` (the sampled-data controllers and TdeDelay,
whose samples are time events) is instantiated with ``eventModeUsed``; the first input set at
a communication point enters Event Mode (``fmi3EnterEventMode``; after initialization the FMU
is there already), reads then give the outputs of the inputs just set, and the next
:meth:`FmuInstance3.do_step` calls ``fmi3UpdateDiscreteStates`` (the FMU takes its sample
there) and ``fmi3EnterStepMode`` before ``fmi3DoStep``. The plant has no Event Mode: it is read
after its step and set before the next one, as the standard's Step Mode allows.
"""
from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64

from .fmi import FmuBase, FmuError, RealPort

#: how many times fmi3UpdateDiscreteStates may ask for another event iteration at one time instant
MAX_EVENT_ITERATIONS = 100


class FmuInstance3(FmuBase):
    """One FMI 3.0 co-simulation instance through fmpy's FMU3Slave, with the interface of ``master.fmi.FmuInstance``."""

    def __init__(self, path: Path | str, instance_name: str) -> None:
        super().__init__(path, instance_name)
        self.event_mode = bool(self.md.coSimulation.hasEventMode)
        self.in_event_mode = False
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self._unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        try:
            self.fmu.instantiate(loggingOn=True, eventModeUsed=self.event_mode,
                                 logMessage=lambda env, status, category, message: self.log(status, category, message))
        except Exception:
            self._fail("fmi3InstantiateCoSimulation", 3)
        self._component = self.fmu.component
        f = self.fmu._functions
        self._get_real, self._set_real, self._do_step = f["fmi3GetFloat64"], f["fmi3SetFloat64"], f["fmi3DoStep"]
        self._enter_event, self._enter_step = f["fmi3EnterEventMode"], f["fmi3EnterStepMode"]
        self._update = f["fmi3UpdateDiscreteStates"]
        # the outputs of fmi3DoStep and fmi3UpdateDiscreteStates, allocated once
        self._flags = [fmi3Boolean() for _ in range(5)]
        self._time = fmi3Float64()
        self._step_out = (*[ctypes.byref(b) for b in self._flags[:3]], ctypes.byref(self._time))
        self._update_out = (*[ctypes.byref(b) for b in self._flags], ctypes.byref(self._time))
        self._alive = True

    # --------------------------------------------------------------- values
    def set_start_values(self, values: dict[str, float | int]) -> None:
        for name, value in values.items():
            v = self.variables[name]
            if v.type == "Int32":
                self.call(f"setInt32({name})", self.fmu.setInt32, [v.valueReference], [int(value)])
            else:
                self.call(f"setFloat64({name})", self.fmu.setFloat64, [v.valueReference], [float(value)])

    def initialize(self, start_time: float, stop_time: float | None, start_values: dict) -> None:
        self.call("enterInitializationMode", self.fmu.enterInitializationMode, None, start_time, stop_time)
        self.set_start_values(start_values)
        self.call("exitInitializationMode", self.fmu.exitInitializationMode)
        self.in_event_mode = self.event_mode  # eventModeUsed: Initialization Mode is left into Event Mode
        if self.messages and any(m.startswith("[Error]") for m in self.messages):
            self._fail("exitInitializationMode", 3)

    def real_port(self, names: Sequence[str]) -> RealPort3:
        return RealPort3(self, [self.vr(n) for n in names])

    # --------------------------------------------------------------- events
    def enter_event_mode(self) -> None:
        """fmi3EnterEventMode, when the FMU has Event Mode and is in Step Mode (before inputs are set)."""
        if self.event_mode and not self.in_event_mode:
            status = self._enter_event(self._component)
            if status > 1:
                self._fail("enterEventMode", status)
            self.in_event_mode = True

    def _leave_event_mode(self) -> None:
        """fmi3UpdateDiscreteStates until no further event iteration is asked for, then fmi3EnterStepMode."""
        need_update, terminate = self._flags[0], self._flags[1]
        for _ in range(MAX_EVENT_ITERATIONS):
            status = self._update(self._component, *self._update_out)
            if status > 1:
                self._fail("updateDiscreteStates", status)
            if terminate.value:
                raise FmuError(f"{self.name}: updateDiscreteStates asked to terminate the simulation")
            if not need_update.value:
                break
        else:
            raise FmuError(f"{self.name}: updateDiscreteStates asked for more than {MAX_EVENT_ITERATIONS} "
                           "event iterations at one time instant")
        status = self._enter_step(self._component)
        if status > 1:
            self._fail("enterStepMode", status)
        self.in_event_mode = False

    def do_step(self, t: float, h: float) -> None:
        if self.in_event_mode:
            self._leave_event_mode()
        status = self._do_step(self._component, t, h, True, *self._step_out)
        if status > 1:
            self._fail(f"doStep(t = {t:.6g} s, h = {h:g} s)", status)
        if self._flags[1].value:
            raise FmuError(f"{self.name}: doStep(t = {t:.6g} s, h = {h:g} s) asked to terminate the simulation")

    # ------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """fmi3Reset: back to Instantiated, with the collected log cleared."""
        self.messages.clear()
        self.in_event_mode = False
        self.call("reset", self.fmu.reset)


# fmi3GetFloat64/fmi3SetFloat64 with every pointer argument as a plain address
_FLOAT64_AT = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                               ctypes.c_size_t)


def _at(fn: Any) -> Any:
    address = ctypes.cast(fn, ctypes.c_void_p).value
    assert address is not None
    return _FLOAT64_AT(address)


class RealPort3(RealPort):
    """A fixed list of Float64 variables of one FMI 3.0 FMU, with preallocated C arrays (``RealPort``'s interface).

    Setting enters Event Mode first when the FMU uses it (:meth:`FmuInstance3.enter_event_mode`).
    """

    def __init__(self, inst: FmuInstance3, vrs: Sequence[int]) -> None:
        super().__init__(inst, vrs)
        self.inst3 = inst
        self._get3_at, self._set3_at = _at(inst._get_real), _at(inst._set_real)

    def read(self) -> Any:
        status = self._get(self._c, self._vr, self.n, self._buf, self.n)
        if status > 1:
            self.inst._fail("getFloat64", status)
        return self.values

    def write(self) -> None:
        """Send the current contents of ``values`` to the FMU."""
        self.inst3.enter_event_mode()
        status = self._set(self._c, self._vr, self.n, self._buf, self.n)
        if status > 1:
            self.inst._fail("setFloat64", status)

    def read_into(self, address: int) -> None:
        """getFloat64 into the ``n`` doubles at ``address``."""
        status = self._get3_at(self._c, self._vr_address, self.n, address, self.n)
        if status > 1:
            self.inst._fail("getFloat64", status)

    def write_from(self, address: int) -> None:
        """setFloat64 from the ``n`` doubles at ``address``."""
        self.inst3.enter_event_mode()
        status = self._set3_at(self._c, self._vr_address, self.n, address, self.n)
        if status > 1:
            self.inst._fail("setFloat64", status)

    def write_joined(self, head: memoryview[float], tail: Sequence[float]) -> None:
        """setFloat64 from the doubles of ``head`` (e.g. a slice of a table row) followed by ``tail``."""
        m = len(head)
        self._doubles[:m] = head
        self._buf[m:] = tail
        self.inst3.enter_event_mode()
        status = self._set3_at(self._c, self._vr_address, self.n, self._address, self.n)
        if status > 1:
            self.inst._fail("setFloat64", status)
