"""Outputs read in Initialization Mode, through fmpy's raw FMI 2.0 and FMI 3.0 APIs: an importer may read
them there to settle the initial exchange (OMSimulator does), and they must be those of the parameters and
inputs set, not of the defaults the FMU was instantiated with."""
from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.fmu

# FMU, a parameter, a value other than its default, an output that depends on it at t = 0 (none of TdeDelay's
# does: it delays nothing yet)
CASES = [
    ("CablePlant", "m2", 1.5, "ddq[1]"),
    ("Reference", "amplitude_1[1]", 2.0, "dqd[1]"),
    ("PidFontsm", "K_p[1]", 50.0, "tau[1]"),
    ("PidNftsm", "K_p[1]", 50.0, "tau[1]"),
    ("Pid", "K_p[1]", 1000.0, "tau[1]"),
    ("TdeSmc", "lambda_1[1]", 4.0, "tau[1]"),
]


class Instance:
    """One instance of an FMI 2.0 or 3.0 FMU in Initialization Mode, through fmpy's raw API."""

    def __init__(self, path: Path, version: int, name: str) -> None:
        from fmpy import extract, read_model_description

        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        self.version = version
        unzipped = extract(str(path))
        if version == 2:
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=name, instanceName="i")
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=name, instanceName="i")
            self.fmu.instantiate()
            self.fmu.enterInitializationMode(startTime=0.0)

    def set(self, names: list[str], values: list[float]) -> None:
        vrs = [self.vr[n] for n in names]
        (self.fmu.setReal if self.version == 2 else self.fmu.setFloat64)(vrs, values)

    def get(self, name: str) -> float:
        return (self.fmu.getReal if self.version == 2 else self.fmu.getFloat64)([self.vr[name]])[0]

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, parameter, value, output", CASES, ids=[c[0] for c in CASES])
def test_an_output_read_in_initialization_mode_is_that_of_the_parameters_set(fmu_dir, fmu3_dir, version, name,
                                                                              parameter, value, output):
    """Set the inputs (0.1, 0.2, ...) and one parameter in Initialization Mode, then read an output there and
    again after exitInitializationMode with nothing set in between: the same value, and not the value that the
    default parameter gives (a second instance, the same inputs)."""
    path = (fmu_dir if version == 2 else fmu3_dir) / f"{name}.fmu"
    changed, default = Instance(path, version, name), Instance(path, version, name)
    try:
        for inst in (changed, default):
            inst.set(inst.inputs, [0.1 * (k + 1) for k in range(len(inst.inputs))])
        changed.set([parameter], [value])
        in_init, with_default = changed.get(output), default.get(output)
        changed.fmu.exitInitializationMode()
        default.fmu.exitInitializationMode()
        assert changed.get(output) == in_init
        assert in_init != with_default, "the case does not show the parameter"
    finally:
        changed.close()
        default.close()
