"""Every FMU's ModelStructure is truthful: setting an input changes only the outputs that declare it.

For every FMU, after each doStep each input is set again to the same value and then to
another one; after every set all outputs are read, and an output that changed must list
that input among its dependencies in the built modelDescription.xml. An output declared
independent of every input therefore never changes when inputs are set.
"""
from __future__ import annotations

import pytest

from master.builder.layout import fmu_specs
from tests.integration.fmu_driver import Fmu

pytestmark = pytest.mark.fmu
H = 1e-3


def _input_value(k: int, j: int) -> float:
    return 0.05 * ((k * 7 + j * 3) % 11 - 5) + 0.01 * j


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_only_declared_dependencies_change_an_output(fmu_dir, name):
    fmu = Fmu(fmu_dir / f"{name}.fmu", name)
    try:
        deps = fmu.dependencies()
        assert set(deps) == set(fmu.outputs)
        fmu.start(stop_time=1.0)
        changes = 0
        first = fmu.get(fmu.outputs)
        for k in range(12):
            if k:
                fmu.slave.doStep(currentCommunicationPoint=(k - 1) * H, communicationStepSize=H)
            before = fmu.get(fmu.outputs)
            assert fmu.get(fmu.outputs) == before, "reading changed an output"
            for j, u in enumerate(fmu.inputs):
                value = _input_value(k, j)
                for v in (fmu.get([u])[0], value, value + 0.125):  # the same value again, then new ones
                    fmu.set([u], [v])
                    after = fmu.get(fmu.outputs)
                    for out, a, b in zip(fmu.outputs, before, after):
                        if a != b:
                            assert u in deps[out], f"setting {u} changed {out} ({a!r} -> {b!r}), which does " \
                                                   f"not declare it (declares {sorted(deps[out])})"
                            changes += 1
                    before = after
        if any(deps.values()):
            assert changes > 0, "no set ever changed an output: the test would prove nothing"
        assert fmu.get(fmu.outputs) != first, "the outputs never moved: the test would prove nothing"
    finally:
        fmu.free()


@pytest.mark.parametrize("name", ["PidFontsm", "PidNftsm", "Pid", "TdeSmc", "TdeDelay"])
def test_a_joint_s_inputs_never_change_the_other_joint_s_outputs(fmu_dir, name):
    fmu = Fmu(fmu_dir / f"{name}.fmu", name)
    try:
        fmu.start(stop_time=1.0)
        for out, ins in fmu.dependencies().items():
            joint = out[-3:]
            assert ins and all(i.endswith(joint) for i in ins), (out, ins)
    finally:
        fmu.free()
