"""Drive a built FMI 3.0 FMU through the raw C functions that fmpy's FMU3Slave loaded (statuses returned, never raised).

Shared by the FMI 3.0 integration tests and their child processes. The logger keeps every message
with its status and category.
"""
from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi3 import (
    FMU3Slave,
    fmi3Boolean,
    fmi3Float64,
    fmi3Int32,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
    fmi3ValueReference,
)

OK, WARNING, DISCARD, ERROR, FATAL = range(5)


class Raw3:
    """One FMI 3.0 FMU, loaded once; :meth:`instantiate` makes an instance (``c``) that the methods drive."""

    def __init__(self, path: Path | str, unzip: str | None = None) -> None:
        self.md = read_model_description(str(path), validate=False)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.unzip = unzip or extract(str(path))
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="raw")
        self.f = self.fmu._functions
        self.log: list[tuple[int, str | None, str]] = []
        self._logger = fmi3LogMessageCallback(self._log)
        self.c: Any = None

    def _log(self, env: Any, status: int, category: bytes | None, message: bytes | None) -> None:
        self.log.append((status, category.decode() if category else None, message.decode() if message else ""))

    # ------------------------------------------------------------ instances
    def instantiate(self, name: str = "raw", event_mode: bool = False, logging: bool = True,
                    token: str | None = None, resources: str | None = "", required: Sequence[int] = ()) -> Any:
        """fmi3InstantiateCoSimulation (``resources`` "": the unpacked FMU's resources folder); the instance."""
        path = str(Path(self.unzip) / "resources") + "/" if resources == "" else resources
        req = (fmi3ValueReference * max(1, len(required)))(*required)
        self.c = self.f["fmi3InstantiateCoSimulation"](
            name.encode() if name is not None else None, (self.md.guid if token is None else token).encode(),
            path.encode() if path is not None else None, False, logging, event_mode, False, req, len(required),
            None, self._logger, fmi3IntermediateUpdateCallback())
        return self.c

    def __call__(self, name: str, *args: Any) -> int:
        return int(self.f[name](self.c, *args))

    def free(self) -> None:
        if self.c:
            self.f["fmi3FreeInstance"](self.c)
        self.c = None

    def start(self, event_mode: bool = False, stop: float | None = 2.0, start_values: dict | None = None) -> None:
        """A fresh instance in Event Mode (``event_mode``) or Step Mode after initialization at t = 0."""
        self.free()
        assert self.instantiate(event_mode=event_mode)
        self.init(stop, start_values)

    def init(self, stop: float | None = 2.0, start_values: dict | None = None) -> None:
        assert self("fmi3EnterInitializationMode", False, 0.0, 0.0, stop is not None, stop or 0.0) == OK, self.log
        for name, value in (start_values or {}).items():
            if self.vars[name].type == "Int32":
                assert self.set_int32([name], [value]) == OK, self.log
            else:
                assert self.set([name], [value]) == OK, self.log
        assert self("fmi3ExitInitializationMode") == OK, self.log

    # --------------------------------------------------------------- values
    def refs(self, names: Sequence[str]) -> Any:
        return (fmi3ValueReference * max(1, len(names)))(*[self.vr[n] for n in names])

    def get(self, names: Sequence[str], n_values: int | None = None) -> tuple[int, list[float]]:
        n = len(names) if n_values is None else n_values
        out = (fmi3Float64 * max(1, n))()
        status = self("fmi3GetFloat64", self.refs(names), len(names), out, n)
        return status, list(out)[: len(names)]

    def set(self, names: Sequence[str], values: Sequence[float]) -> int:
        buf = (fmi3Float64 * max(1, len(values)))(*values)
        return self("fmi3SetFloat64", self.refs(names), len(names), buf, len(values))

    def get_int32(self, names: Sequence[str]) -> tuple[int, list[int]]:
        out = (fmi3Int32 * max(1, len(names)))()
        return self("fmi3GetInt32", self.refs(names), len(names), out, len(names)), list(out)[: len(names)]

    def set_int32(self, names: Sequence[str], values: Sequence[int]) -> int:
        buf = (fmi3Int32 * max(1, len(values)))(*values)
        return self("fmi3SetInt32", self.refs(names), len(names), buf, len(values))

    # ----------------------------------------------------------- stepping
    def step(self, t: float, h: float) -> tuple[int, tuple[bool, bool, bool, float]]:
        """fmi3DoStep; its four outputs, preset to values the FMU must overwrite."""
        event, terminate, early = fmi3Boolean(True), fmi3Boolean(True), fmi3Boolean(True)
        last = fmi3Float64(-12345.0)
        status = self("fmi3DoStep", t, h, True, ctypes.byref(event), ctypes.byref(terminate), ctypes.byref(early),
                      ctypes.byref(last))
        return status, (event.value, terminate.value, early.value, last.value)

    def update(self) -> tuple[int, tuple[bool, bool, bool, bool, bool, float]]:
        """fmi3UpdateDiscreteStates and its six outputs."""
        flags = [fmi3Boolean(True) for _ in range(5)]
        nxt = fmi3Float64(-1.0)
        status = self("fmi3UpdateDiscreteStates", *[ctypes.byref(b) for b in flags], ctypes.byref(nxt))
        return status, (*[b.value for b in flags], nxt.value)  # type: ignore[return-value]

    def event_exchange(self, t: float, h: float, inputs: Sequence[str], values: Sequence[float],
                       outputs: Sequence[str], enter: bool = True) -> list[float]:
        """The Event Mode exchange of one sample: (EnterEventMode), set, get, UpdateDiscreteStates, EnterStepMode,
        DoStep; every status OK. Returns the outputs read."""
        if enter:
            assert self("fmi3EnterEventMode") == OK, self.log
        assert self.set(inputs, values) == OK, self.log
        status, y = self.get(outputs)
        assert status == OK, self.log
        assert self.update()[0] == OK, self.log
        assert self("fmi3EnterStepMode") == OK, self.log
        assert self.step(t, h)[0] == OK, self.log
        return y

    def errors(self) -> list[tuple[int, str | None, str]]:
        return [e for e in self.log if e[0] >= ERROR]
