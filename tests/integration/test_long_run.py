"""Long runs (slow: `python -m pytest -m slow`): the long-run behaviour of both adaptive gains."""
import numpy as np
import pytest

from master.config import RunSpec
from master.cosim import run

pytestmark = [pytest.mark.slow, pytest.mark.fmu]


@pytest.mark.parametrize("scenario", ["sine", "triangle"])
def test_van_gain_keeps_growing_while_the_proposed_gain_stays_bounded(fmu_dir, scenario):
    van = run(RunSpec(controller="pid_nftsm", scenario=scenario, stop_time=40.0), str(fmu_dir), progress=False)
    ours = run(RunSpec(controller="pid_fontsm", scenario=scenario, stop_time=40.0), str(fmu_dir), progress=False)
    assert van.ok and ours.ok
    t = van.column("time")
    for j in (1, 2):
        k = van.column(f"controller.k_hat[{j}]")
        assert np.all(np.diff(k) >= 0)
        assert k[-1] > k[np.searchsorted(t, 20.0)] > k[np.searchsorted(t, 5.0)]  # still growing late in the run
        kp = ours.column(f"controller.k_hat[{j}]")
        assert 1.0 <= kp.min() and kp.max() <= 10.0
        late = t > 30.0
        assert np.median(kp[late]) < 1.1  # back near k1min when tracking is good
