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


class ClosedLoop:
    """CablePlant, a controller, Reference and TdeDelay wired as a stranger's engine would, Gauss-Seidel order.

    :meth:`exchange` does the exchanges at a communication point and returns the row
    (t, reference, plant, tde, controller), :meth:`step` steps every FMU.
    """

    def __init__(self, fmu_dir: Path, stop: float, controller: str = "PidFontsm") -> None:
        from controller_fmu.base import INPUT_NAMES
        from master.cosim import PLANT_OUTPUTS, TDE_OUTPUTS
        from signal_fmu.reference import REFERENCE_OUTPUTS

        self.plant = Fmu(fmu_dir / "CablePlant.fmu", "plant")
        self.ctrl = Fmu(fmu_dir / f"{controller}.fmu", "controller")
        self.ref, self.tde = Fmu(fmu_dir / "Reference.fmu", "reference"), Fmu(fmu_dir / "TdeDelay.fmu", "tde")
        self.fmus = (self.ctrl, self.tde, self.plant, self.ref)
        for f in self.fmus:
            f.start(stop_time=stop)
        self.get_y, _ = self.plant.port(PLANT_OUTPUTS)
        _, self.set_tau = self.plant.port(["tau[1]", "tau[2]"])
        self.get_r, _ = self.ref.port(REFERENCE_OUTPUTS)
        _, self.set_dq = self.tde.port(["dq[1]", "dq[2]"])
        _, self.set_tde_tau = self.tde.port(["tau[1]", "tau[2]"])
        self.get_d, _ = self.tde.port(TDE_OUTPUTS)
        _, self.set_u = self.ctrl.port(INPUT_NAMES)
        self.get_out, _ = self.ctrl.port(self.ctrl.outputs)
        self.do_steps = [f.stepper() for f in self.fmus]

    def exchange(self, t: float) -> list[float]:
        y = self.get_y()
        r = self.get_r()
        self.set_dq(y[2:4])
        d = self.get_d()
        self.set_u([*r, *y[:4], *d])
        out = self.get_out()
        self.set_tau(out[:2])
        self.set_tde_tau(out[:2])
        return [t, *r, *y, *d, *out]

    def step(self, t: float, dt: float) -> None:
        for do_step in self.do_steps:
            do_step(t, dt)

    def free(self) -> None:
        for f in self.fmus:
            f.free()
