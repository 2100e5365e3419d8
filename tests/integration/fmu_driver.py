"""Drive the built FMUs with fmpy as a stranger's engine would (shared by the integration tests)."""
from __future__ import annotations

import ctypes
import shutil
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


class Fmu:
    """One instance of a built FMU through fmpy's FMU2Slave, with its variables by name."""

    def __init__(self, path: Path, name: str, unzip: str | None = None) -> None:
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self._own_unzip = unzip is None
        self.unzip = extract(str(path)) if unzip is None else unzip
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate()

    def start(self, stop_time: float | None = None, start_values: dict | None = None) -> None:
        s = self.slave
        s.setupExperiment(startTime=0.0, stopTime=stop_time)
        s.enterInitializationMode()
        for name, value in (start_values or {}).items():
            if self.vars[name].type == "Integer":
                s.setInteger([self.vr[name]], [value])
            else:
                s.setReal([self.vr[name]], [value])
        s.exitInitializationMode()

    def port(self, names):
        """(get, set) of the Real variables ``names`` through the FMI C functions, on preallocated arrays."""
        n = len(names)
        vr = (ctypes.c_uint * n)(*[self.vr[m] for m in names])
        buf = (ctypes.c_double * n)()
        c, fget, fset = self.slave.component, self.slave._functions["fmi2GetReal"], self.slave._functions["fmi2SetReal"]

        def get():
            if fget(c, vr, n, buf) != 0:
                raise RuntimeError(f"{self.slave.instanceName}: fmi2GetReal{tuple(names)} failed")
            return list(buf)

        def put(values):
            buf[:] = values
            if fset(c, vr, n, buf) != 0:
                raise RuntimeError(f"{self.slave.instanceName}: fmi2SetReal{tuple(names)} failed")
        return get, put

    def stepper(self):
        """doStep(t, h) through the FMI C function; raises on a status other than OK."""
        c, f = self.slave.component, self.slave._functions["fmi2DoStep"]

        def step(t, h):
            if f(c, t, h, 1) != 0:
                raise RuntimeError(f"{self.slave.instanceName}: fmi2DoStep({t!r}, {h!r}) failed")
        return step

    def get(self, names):
        return self.slave.getReal([self.vr[n] for n in names])

    def set(self, names, values) -> None:
        self.slave.setReal([self.vr[n] for n in names], list(values))

    def dependencies(self) -> dict[str, set[str]]:
        """The inputs each output declares in ModelStructure/Outputs."""
        return {u.variable.name: {d.name for d in (u.dependencies or [])} for u in self.md.outputs}

    def free(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()
        if self._own_unzip:
            shutil.rmtree(self.unzip, ignore_errors=True)
