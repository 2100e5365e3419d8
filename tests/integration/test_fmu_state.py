"""FMU state through fmpy: get/set, serialize/deserialize, and a closed-loop rollback continue bit for bit."""
from __future__ import annotations

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from master.builder.layout import fmu_specs
from tests.integration.fmu_driver import ClosedLoop, Fmu

pytestmark = pytest.mark.fmu
H = 1e-3


def _inputs(fmu: Fmu, k: int) -> list[float]:
    return [0.3 * np.sin(0.02 * k * (j + 1)) + 0.01 * j for j in range(len(fmu.inputs))]


def _run(fmu: Fmu, k0: int, n: int) -> list[list[float]]:
    """n steps from sample k0: set the inputs, read the outputs, step; the outputs of every step."""
    rows = []
    for k in range(k0, k0 + n):
        if fmu.inputs:
            fmu.set(fmu.inputs, _inputs(fmu, k))
        rows.append(fmu.get(fmu.outputs))
        fmu.slave.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        rows.append(fmu.get(fmu.outputs))
    return rows


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_get_step_set_step_continues_bit_for_bit(fmu_dir, name):
    fmu = Fmu(fmu_dir / f"{name}.fmu", name)
    try:
        assert fmu.md.coSimulation.canGetAndSetFMUstate and fmu.md.coSimulation.canSerializeFMUstate
        fmu.start(stop_time=1.0)
        _run(fmu, 0, 30)
        state = fmu.slave.getFMUstate()
        first = _run(fmu, 30, 50)
        fmu.slave.setFMUstate(state)
        assert _run(fmu, 30, 50) == first
        fmu.slave.setFMUstate(state)  # a state can be set again
        assert _run(fmu, 30, 50) == first
        assert first[0] != first[-1], "the outputs never moved: the test would prove nothing"
        fmu.slave.freeFMUstate(state)
    finally:
        fmu.free()


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_a_serialized_state_continues_bit_for_bit_in_a_fresh_instance(fmu_dir, name):
    fmu = Fmu(fmu_dir / f"{name}.fmu", name)
    unzip = fmu.unzip
    try:
        fmu.start(stop_time=1.0)
        _run(fmu, 0, 30)
        state = fmu.slave.getFMUstate()
        data = fmu.slave.serializeFMUstate(state)
        fmu.slave.freeFMUstate(state)
        first = _run(fmu, 30, 50)
        fmu.slave.terminate()
        fmu.slave.freeInstance()
        fresh = Fmu(fmu_dir / f"{name}.fmu", f"{name}_fresh", unzip=unzip)
        restored = fresh.slave.deSerializeFMUstate(data)
        fresh.slave.setFMUstate(restored)
        fresh.slave.freeFMUstate(restored)
        assert _run(fresh, 30, 50) == first
        fresh.free()
    finally:
        import shutil
        shutil.rmtree(unzip, ignore_errors=True)


def test_a_state_of_another_fmu_is_refused(fmu_dir):
    a, b = Fmu(fmu_dir / "PidFontsm.fmu", "a"), Fmu(fmu_dir / "Pid.fmu", "b")
    try:
        a.start(stop_time=1.0)
        b.start(stop_time=1.0)
        data = a.slave.serializeFMUstate(a.slave.getFMUstate())
        with pytest.raises(FMICallException):
            b.slave.deSerializeFMUstate(data)
        with pytest.raises(FMICallException):
            b.slave.deSerializeFMUstate(data[:-5])
    finally:
        a.free()
        b.free()


def test_a_closed_loop_rolled_back_runs_again_identically(fmu_dir):
    loop = ClosedLoop(fmu_dir, 2.0)
    try:
        def run(k0, k1):
            rows = []
            for k in range(k0, k1):
                rows.append(loop.exchange(k * H))
                loop.step(k * H, H)
            rows.append(loop.exchange(k1 * H))
            return np.array(rows)

        run(0, 1000)
        states = [f.slave.getFMUstate() for f in loop.fmus]
        first = run(1000, 2000)
        for f, s in zip(loop.fmus, states):
            f.slave.setFMUstate(s)
        again = run(1000, 2000)
        assert np.array_equal(first, again)
        assert not np.array_equal(first[0], first[-1])
    finally:
        loop.free()
