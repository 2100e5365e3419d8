"""Golden regression of the headline numbers: a 3 s ``cable-cosim run`` of the proposed law on the sine and of
TDE-SMC on the triangle, at Table 1's gains, steady-phase RMS error (t > 2 s) and peak torque per joint.

These are the one place where expected numbers are typed in: they guard the paper's results from an unnoticed
change. They were obtained with ``cable-cosim run --controller C --scenario S --stop-time 3`` at commit 84bc219
(the sidecar's ``metrics``, printed with repr), and agree to 1e-10 between the compiled kernels and the Python
kernels (``CABLE_COSIM_KERNELS=python``). A change of these numbers must be justified in its commit (a fix of
the model or of a law, with the reason) and the values updated with it; a change that is not meant to alter the
results must leave them within the tolerance.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from master.results.csv_file import read_csv
from master.results.metrics import run_metrics
from tests.integration.stems import stem

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
RTOL = 1e-9

GOLDEN = {
    ("pid_fontsm", "sine"): {
        "rms_e_steady[1]": 5.928517164470661e-06, "rms_e_steady[2]": 2.469928251994584e-06,
        "max_abs_tau[1]": 254.09879956088736, "max_abs_tau[2]": 237.34285005503142,
    },
    ("tde_smc", "triangle"): {
        "rms_e_steady[1]": 0.22490336955392892, "rms_e_steady[2]": 0.21222489148365128,
        "max_abs_tau[1]": 244.148725730734, "max_abs_tau[2]": 214.4427302936383,
    },
}


@pytest.mark.parametrize("controller, scenario", list(GOLDEN))
def test_the_headline_numbers_have_not_changed(fmu_dir, tmp_path, controller, scenario):
    r = subprocess.run([sys.executable, "-m", "master.cli", "run", "--controller", controller, "--scenario", scenario,
                        "--stop-time", "3", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path), "--no-plot",
                        "--progress", "off"], env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    name = stem(controller=controller, scenario=scenario, stop_time=3.0)
    meta = json.loads((tmp_path / f"{name}.json").read_text())
    series = read_csv(tmp_path / f"{name}.csv")
    assert len(series) == 3001
    from_csv = run_metrics(series, meta["parameters"]["controller"])  # the metrics compare and study report
    for name, expected in GOLDEN[(controller, scenario)].items():
        assert meta["metrics"][name] == pytest.approx(expected, rel=RTOL, abs=0), (name, meta["metrics"][name])
        metric, joint = name[:-3], int(name[-2])
        assert from_csv[joint][metric] == pytest.approx(expected, rel=RTOL, abs=0), (name, from_csv[joint][metric])
