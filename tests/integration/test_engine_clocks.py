"""An engine's clock: time kept as t += h, clamped at the stop time (as OMSimulator does).

The full closed loop (CablePlant, PidFontsm, Reference, TdeDelay) is driven through fmpy
in Gauss-Seidel order with such a clock. The steps then differ from h by rounding, and the
last one is short: 0.0009999999985410568 s at the end of a 20 s run, and a 2 s run adds a
step of about 1.1e-13 s. The run must end without error and give, at every communication
point t_k, exactly the table of ``master.cosim.run``. Each of the seven FMUs is also driven
alone through fmpy's raw FMI 2.0 calls as OMSimulator makes them, without a stop time in
setupExperiment: every call must return OK, the remainder step included.
"""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from master.builder.layout import fmu_specs
from master.config import RunSpec
from master.cosim import run
from tests.integration.fmu_driver import ClosedLoop

pytestmark = pytest.mark.fmu
H = 1e-3


def engine_run(fmu_dir, stop: float):
    """Rows (t, reference, plant, tde, controller) at every communication point, and the step sizes."""
    loop = ClosedLoop(fmu_dir, stop)
    rows, steps = [], []
    try:
        t = 0.0
        while True:
            rows.append(loop.exchange(t))
            if t >= stop:
                return np.array(rows), steps
            t_next = min(t + H, stop)
            loop.step(t, t_next - t)
            steps.append(t_next - t)
            t = t_next
    finally:
        loop.free()


@pytest.mark.parametrize("stop", [2.0, 20.0])
def test_a_clamped_t_plus_h_clock_reproduces_the_master(fmu_dir, stop):
    rows, steps = engine_run(fmu_dir, stop)
    ref = run(RunSpec(stop_time=stop), str(fmu_dir))
    assert ref.ok, ref.message
    n = ref.data.shape[0] - 1
    assert any(s != H for s in steps)  # the clock really is t += h
    if stop == 2.0:
        assert len(steps) == n + 1 and steps[-1] < 1e-12  # the extra step at the end
    else:
        assert len(steps) == n and steps[-1] == pytest.approx(H, rel=1e-8) and steps[-1] != H
    k = np.rint(rows[:, 0] / H).astype(int)
    first = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])  # the first row at each t_k
    assert list(k[first]) == list(range(n + 1))
    assert np.array_equal(rows[first, 1:], ref.data[:, 1:]), "the engine's rows differ from the master's"
    if len(rows) > n + 1:
        # after the 1.1e-13 s step the plant has moved by about 1e-14, and the controller, whose state
        # held (no sample taken), sees that through its derivative terms ((s1 - s1_prev) / h: about 1e-9)
        last, prev = rows[-1], rows[-2]
        np.testing.assert_allclose(last[1:19], prev[1:19], rtol=0, atol=1e-12)
        np.testing.assert_allclose(last[19:], prev[19:], rtol=0, atol=1e-6)


@pytest.mark.fmu
@pytest.mark.parametrize("name", ["PidFontsm", "TdeDelay"])
def test_a_step_of_n_sample_periods_is_n_samples_with_the_inputs_held(fmu_dir, name):
    """doStep(t, 5 h) gives the outputs of five doStep(., h) with the same inputs (zero-order hold), bit for bit."""
    from master.fmi import FmuInstance

    h = 1e-3
    results = []
    for steps in ([5 * h], [h] * 5):
        inst = FmuInstance(fmu_dir / f"{name}.fmu", "sampled")
        try:
            inst.initialize(0.0, 1.0, {})
            ins = [v.name for v in inst.md.modelVariables if v.causality == "input"]
            outs = [v.name for v in inst.md.modelVariables if v.causality == "output"]
            port_in, port_out = inst.real_port(ins), inst.real_port(outs)
            port_in.values[:] = np.linspace(0.1, 0.9, len(ins))
            port_in.write()
            t = 0.0
            for dt in steps:
                inst.do_step(t, dt)
                t += dt
            port_in.write()  # the next sample starts from the same inputs in both runs
            results.append(port_out.read().copy())
        finally:
            inst.close()
    assert np.array_equal(results[0], results[1])


# ------------------------------------------------ OMSimulator's clock, FMU by FMU
FMUS = tuple(fmu_specs())
SAMPLED = {"PidFontsm", "PidNftsm", "Pid", "TdeSmc", "TdeDelay"}
#: the FMUs whose outputs the master's table holds (its default run: PID-FONTSM), by component name
COMPONENT = {"CablePlant": "plant", "PidFontsm": "controller", "Reference": "reference", "TdeDelay": "tde"}
STOP = 2.0


def omsimulator_clock(stop: float, h: float) -> list[tuple[float, float]]:
    """(t, dt) of every step: t += h from 0, the last step clamped at the stop time."""
    steps, t = [], 0.0
    while t < stop:
        t_next = min(t + h, stop)
        steps.append((t, t_next - t))
        t = t_next
    return steps


def source_column(fmu: str, variable: str) -> str:
    """The column of the master's table that feeds input ``variable`` of ``fmu`` (controller_fmu.base.INPUTS)."""
    if fmu in ("CablePlant", "TdeDelay") and variable.startswith("tau["):
        return f"controller.{variable}"
    if variable.startswith(("qd", "dqd", "ddqd")):
        return f"reference.{variable}"
    return f"tde.{variable}" if "delayed" in variable else f"plant.{variable}"


@pytest.fixture(scope="module")
def master_2s(fmu_dir):
    ref = run(RunSpec(stop_time=STOP), fmu_dir, progress=False)
    assert ref.ok, ref.message
    return ref


@pytest.mark.parametrize("name", FMUS)
def test_omsimulators_2_s_clock_without_a_stop_time_ends_every_fmu_with_status_ok(fmu_dir, master_2s, name):
    """FMI 2.0 through fmpy's FMU2Slave as OMSimulator calls it: setupExperiment without a stop time, t += h.

    The inputs of every communication point t_k are the master's (its Gauss-Seidel run of the
    same 2 s). The last step is a rounding remainder of about 1e-13 s. Every FMI call must
    return OK, and after the remainder the outputs must be what the FMUs' docstrings promise:
    held by a sampled-data FMU (no sample taken), integrated over the remainder by the plant,
    the trajectory at t + dt = 2 s exactly for the reference.
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import (
        FMU2Slave,
        calloc,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
        free,
    )

    path = fmu_dir / f"{name}.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    table = master_2s
    n = table.data.shape[0] - 1
    source = [table.column(source_column(name, v)) for v in inputs]
    calls: list[str] = []
    messages: list[str] = []
    logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, category, msg: messages.append(msg.decode()))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = logger
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    unzip = extract(str(path))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name, fmiCallLogger=calls.append)
    clock = omsimulator_clock(STOP, H)
    assert len(clock) == n + 1 and 1e-14 < clock[-1][1] < 1e-12  # 2000 steps of about h, then the remainder
    slave.instantiate(callbacks=callbacks)
    try:
        slave.setupExperiment(startTime=0.0, stopTime=None)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        for k, (t, dt) in enumerate(clock):
            if inputs:
                slave.setReal([vr[v] for v in inputs], [float(col[k]) for col in source])
            before = slave.getReal([vr[v] for v in outputs])
            if name in COMPONENT:  # at every t_k, the master's values: the clock is snapped to the grid
                assert before == [float(table.column(f"{COMPONENT[name]}.{v}")[k]) for v in outputs], (name, k)
            slave.doStep(t, dt)
        after = slave.getReal([vr[v] for v in outputs])
        if inputs:  # the inputs of t = 2 s again
            slave.setReal([vr[v] for v in inputs], [float(col[n]) for col in source])
        again = slave.getReal([vr[v] for v in outputs])
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    refused = [c for c in calls if " -> " in c and c.rsplit(" -> ", 1)[1] != "OK" and " -> 0x" not in c]
    assert not refused and not messages, (refused[:3], messages[:3])
    assert any(c.startswith("fmi2SetupExperiment(") and "stopTimeDefined=0" in c for c in calls), calls[:3]
    assert sum(c.startswith("fmi2DoStep(") for c in calls) == n + 1
    assert any(c.startswith("fmi2Terminate(") for c in calls)
    dt = clock[-1][1]
    if name in SAMPLED:
        assert after == before  # held: no sample taken
        assert again == before  # and none committed: the same inputs give sample 2000 again
    elif name == "Reference":
        assert after == before  # the trajectory at t + dt = 2 s exactly, as before the remainder (on the grid)
        w1, w2 = math.pi / 6, math.pi / 8  # SineReference's defaults: qd = sin(w1 t) + sin(w2 t)
        closed = {"qd": math.sin(w1 * STOP) + math.sin(w2 * STOP),
                  "dqd": w1 * math.cos(w1 * STOP) + w2 * math.cos(w2 * STOP),
                  "ddqd": -w1 * w1 * math.sin(w1 * STOP) - w2 * w2 * math.sin(w2 * STOP)}
        assert after == pytest.approx([closed[v.split("[")[0]] for v in outputs], rel=1e-14, abs=1e-15)
    else:  # the plant integrated over dt with the torque held: q and theta move by their velocity times dt
        y0, y1 = dict(zip(outputs, before)), dict(zip(outputs, after))
        for pos, vel in (("q", "dq"), ("theta", "dtheta")):
            for i in (1, 2):
                p, v = f"{pos}[{i}]", f"{vel}[{i}]"
                assert abs(y0[v] * dt) > 100 * math.ulp(y0[p])  # the move is resolved
                assert y1[p] - y0[p] == pytest.approx(y0[v] * dt, rel=0.05), p
        assert after != before
