"""The master runs either FMI version: ``run --fmi 3`` gives the FMI 2.0 run's table and CSV bit for bit.

Through fmpy's FMI 3.0 API (master.fmi3: the controller in Event Mode, the plant in Step Mode),
for every controller on both references in the three couplings (2 s runs), and through the
command line (the CSV's bytes); the sidecar records the FMI version, which an FMI 2.0 run's
identity does not carry.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from master.config import COUPLINGS, RunSpec
from master.cosim import run
from master.fmi3 import FmuInstance3
from master.registry import controllers
from signal_fmu.reference import SCENARIOS

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
BUILT_IN = ("pid_fontsm", "pid_nftsm", "pid1", "pid2", "tde_smc")


def _paths(folder: Path, spec: RunSpec) -> dict[str, Path]:
    return {name: folder / f"{name}.fmu" for name in ("CablePlant", spec.controller_spec.fmu)}


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_every_controller_gives_the_fmi2_table_bit_for_bit_through_fmi3(fmu_dir, fmu3_dir, scenario, coupling):
    assert set(BUILT_IN) <= set(controllers())
    for controller in BUILT_IN:
        two = RunSpec(controller=controller, scenario=scenario, coupling=coupling, stop_time=2.0)
        three = two.replace(fmi_version=3)
        a = run(two, fmu_paths=_paths(fmu_dir, two), progress=False)
        b = run(three, fmu_paths=_paths(fmu3_dir, three), progress=False)
        assert a.ok and b.ok, (controller, a.message, b.message)
        assert a.columns == b.columns and a.data.shape == b.data.shape == (2001, len(a.columns))
        assert np.array_equal(a.data, b.data), (controller, np.abs(a.data - b.data).max())  # no NaN in an ok run
        assert np.ptp(a.column("controller.tau[1]")) > 0


def test_the_fmi3_run_ids_and_the_fmi2_ones_are_apart_and_fmi2s_unchanged():
    two, three = RunSpec(), RunSpec(fmi_version=3)
    assert "fmi_version" not in two.to_dict() and three.to_dict()["fmi_version"] == 3
    assert two.run_id != three.run_id and two.is_default and not three.is_default
    assert RunSpec(**three.to_dict()) == three
    from master.errors import ConfigError
    with pytest.raises(ConfigError, match=r"fmi = 4 is not allowed: choose one of 2, 3"):
        RunSpec(fmi_version=4)


def test_cable_cosim_run_fmi_3_writes_the_fmi2_csv_byte_for_byte(fmu_dir, fmu3_dir, tmp_path):
    fmus = tmp_path / "fmus"
    shutil.copytree(fmu_dir, fmus)  # the session's fresh builds: up to date, nothing is rebuilt
    shutil.copytree(fmu3_dir, fmus / "fmi3")
    csv = {}
    for version in (2, 3):
        out = tmp_path / f"out{version}"
        proc = subprocess.run([sys.executable, "-m", "master.cli", "run", "--fmi", str(version), "--fmu-dir",
                               str(fmus), "--out", str(out), "--stop-time", "3", "--controller", "pid_nftsm",
                               "--scenario", "triangle", "--no-plot"], cwd=ROOT, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert "building" not in proc.stderr
        [path] = out.glob("*.csv")
        csv[version] = path.read_bytes()
        sidecar = json.loads(path.with_suffix(".json").read_text())
        assert sidecar["status"] == "ok" and sidecar["config"].get("fmi_version", 2) == version
    assert csv[2] == csv[3] and len(csv[2]) > 100_000


def test_an_fmi3_instance_reports_an_fmu_error_with_the_fmus_message(fmu3_dir):
    from master.fmi import FmuError

    ctrl = FmuInstance3(fmu3_dir / "PidFontsm.fmu", "controller")
    try:
        ctrl.initialize(0.0, 1.0, {"K_p[1]": 10.0})
        with pytest.raises(FmuError, match=r"controller: doStep\(t = 0.5 s, h = 0.001 s\) returned Error: controller: "
                                           r"do_step raised ValueError: currentCommunicationPoint 0.5 s"):
            ctrl.do_step(0.5, 1e-3)
    finally:
        ctrl.close()
