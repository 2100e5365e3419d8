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

from controller_fmu.base import INPUT_NAMES
from master.cosim import PLANT_OUTPUTS, TDE_OUTPUTS, RunConfig, run
from signal_fmu.reference import REFERENCE_OUTPUTS
from tests.integration.fmu_driver import Fmu

pytestmark = pytest.mark.fmu
H = 1e-3


def engine_run(fmu_dir, stop: float):
    """Rows (t, reference, plant, tde, controller) at every communication point, and the step sizes."""
    plant, ctrl = Fmu(fmu_dir / "CablePlant.fmu", "plant"), Fmu(fmu_dir / "PidFontsm.fmu", "controller")
    ref, tde = Fmu(fmu_dir / "Reference.fmu", "reference"), Fmu(fmu_dir / "TdeDelay.fmu", "tde")
    fmus = (ctrl, tde, plant, ref)
    rows, steps = [], []
    try:
        for f in fmus:
            f.start(stop_time=stop)
        get_y, _ = plant.port(PLANT_OUTPUTS)
        _, set_tau = plant.port(["tau[1]", "tau[2]"])
        get_r, _ = ref.port(REFERENCE_OUTPUTS)
        _, set_dq = tde.port(["dq[1]", "dq[2]"])
        _, set_tde_tau = tde.port(["tau[1]", "tau[2]"])
        get_d, _ = tde.port(TDE_OUTPUTS)
        _, set_u = ctrl.port(INPUT_NAMES)
        get_out, _ = ctrl.port(ctrl.outputs)
        do_steps = [f.stepper() for f in fmus]
        t = 0.0
        while True:
            y = get_y()
            r = get_r()
            set_dq(y[2:4])
            d = get_d()
            set_u([*r, *y[:4], *d])
            out = get_out()
            rows.append([t, *r, *y, *d, *out])
            if t >= stop:
                return np.array(rows), steps
            set_tau(out[:2])
            set_tde_tau(out[:2])
            t_next = min(t + H, stop)
            dt = t_next - t
            for do_step in do_steps:
                do_step(t, dt)
            steps.append(dt)
            t = t_next
    finally:
        for f in fmus:
            f.free()


@pytest.mark.parametrize("stop", [2.0, 20.0])
def test_a_clamped_t_plus_h_clock_reproduces_the_master(fmu_dir, stop):
    rows, steps = engine_run(fmu_dir, stop)
    ref = run(RunConfig(stop_time=stop, fmu_dir=str(fmu_dir)))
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
