"""An engine's clock: time kept as t += h, clamped at the stop time (as OMSimulator does).

The full closed loop (CablePlant, PidFontsm, Reference, TdeDelay) is driven through fmpy
in Gauss-Seidel order with such a clock. The steps then differ from h by rounding, and the
last one is short: 0.0009999999985410568 s at the end of a 20 s run, and a 2 s run adds a
step of about 1.1e-13 s. The run must end without error and give, at every communication
point t_k, exactly the table of ``master.cosim.run``.
"""
from __future__ import annotations

import numpy as np
import pytest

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
