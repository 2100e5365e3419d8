"""A controller from outside the project: examples/tdc, installed as a package, runs like a built-in law.

The example is installed with pip into a folder of its own (``--target``), which the commands get on
PYTHONPATH: its entry point (group ``cable_cosim.controllers``) is then what registers it, exactly as an
installed plugin. Through the command line: ``build`` builds its FMU, which fmpy validates; ``info``
lists its parameters with units; ``run --controller tdc`` gives the torque of classic time-delay control
(recomputed here from the recorded inputs with the law typed in again); a bad gain is one line; a study
runs it beside a built-in law; and ``tune`` tunes its gains like a built-in law's.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from master.results.csv_file import read_csv
from tests.integration.stems import stem

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def plugin(tmp_path_factory, fmu_dir):
    """(environment with the example installed, a folder with the project's FMUs and the plugin's built)."""
    site = tmp_path_factory.mktemp("site")
    source = tmp_path_factory.mktemp("source") / "tdc"  # a copy: the build leaves its build/ folder there
    shutil.copytree(ROOT / "examples" / "tdc", source, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site),
                           str(source)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    fmus = tmp_path_factory.mktemp("fmus")
    for fmu in fmu_dir.glob("*.fmu"):
        shutil.copy(fmu, fmus)
    build = cli(env, "build", "--out", str(fmus))
    assert build.returncode == 0, build.stderr
    assert f"built {fmus}/Tdc.fmu" in build.stderr and "built" not in build.stderr.replace(f"built {fmus}/Tdc.fmu", "")
    return env, fmus


def cli(env: dict[str, str], *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "master.cli", *args], env=env, capture_output=True, text=True,
                          timeout=600, cwd=cwd)
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def test_the_plugins_fmu_is_built_valid_and_self_contained(plugin):
    import zipfile

    from fmpy.validation import validate_fmu

    _, fmus = plugin
    assert validate_fmu(str(fmus / "Tdc.fmu")) == []
    with zipfile.ZipFile(fmus / "Tdc.fmu") as z:
        carried = {n.split("/")[1] for n in z.namelist() if n.startswith("resources/cable_cosim_")}
    assert {c.rsplit("_Tdc_", 1)[1] for c in carried if "_Tdc_" in c} >= {"cable_cosim_tdc", "controller_fmu",
                                                                          "fmu_support"}


def test_info_lists_the_plugins_parameters_with_units(plugin):
    env, fmus = plugin
    proc = cli(env, "info", str(fmus / "Tdc.fmu"))
    assert proc.returncode == 0
    rows = {line.split()[0]: line.split() for line in proc.stdout.splitlines()[3:]}
    assert rows["K_p[1]"][1:4] == ["parameter", "100.0", "1/s2"] and rows["K_d[2]"][1:4] == ["parameter", "20.0", "1/s"]
    assert rows["tau[1]"][1] == "output" and rows["H_hat[2]"][1] == "output"


def test_run_gives_the_torque_of_classic_time_delay_control(plugin, tmp_path):
    env, fmus = plugin
    proc = cli(env, "run", "--controller", "tdc", "--set", "controller.K_p[1]=50", "--stop-time", "1",
               "--fmu-dir", str(fmus), "--out", str(tmp_path), "--no-plot", "--progress", "off")
    assert proc.returncode == 0, proc.stderr
    name = stem(controller="tdc", stop_time=1.0, overrides={"controller.K_p[1]": 50.0})
    df = read_csv(tmp_path / f"{name}.csv")
    meta = json.loads((tmp_path / f"{name}.json").read_text())
    assert meta["status"] == "ok" and len(df) == 1001 and meta["controller_fmu"] == "Tdc.fmu"
    for i, (k_p, k_d, m_bar) in enumerate(((50.0, 20.0, 0.15), (100.0, 20.0, 0.15)), start=1):
        e = df[f"reference.qd[{i}]"] - df[f"plant.q[{i}]"]
        de = df[f"reference.dqd[{i}]"] - df[f"plant.dq[{i}]"]
        u = df[f"reference.ddqd[{i}]"] + k_d * de + k_p * e
        tau = m_bar * u + df[f"tde.tau_delayed[{i}]"] - m_bar * df[f"tde.ddq_delayed[{i}]"]
        np.testing.assert_allclose(df[f"controller.tau[{i}]"], tau, rtol=1e-12, atol=1e-9)
    # the plant tracks under it: the error falls from the initial 5 deg
    assert abs(df["reference.qd[1]"].iloc[-1] - df["plant.q[1]"].iloc[-1]) < 0.01


def test_a_bad_plugin_gain_is_one_line(plugin, tmp_path):
    env, fmus = plugin
    proc = cli(env, "run", "--controller", "tdc", "--set", "controller.K_d[2]=-1", "--fmu-dir", str(fmus),
               "--out", str(tmp_path))
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: controller parameter K_d[2] = -1.0 is not allowed: must be finite and > 0"


def test_a_study_runs_the_plugin_beside_a_built_in_law(plugin, tmp_path):
    env, fmus = plugin
    study = tmp_path / "tdc.toml"
    study.write_text('controllers = ["tdc", "tde_smc"]\nscenarios = ["sine"]\nstop_time = 0.5\n'
                     '[monte_carlo]\nsamples = 2\nseed = 3\n"plant.m2" = { uniform = [0.9, 1.1], relative = true }\n')
    proc = cli(env, "study", str(study), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmus), "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    runs = read_csv(tmp_path / "out" / "runs.csv")
    assert sorted(runs["controller"]) == ["tdc", "tdc", "tde_smc", "tde_smc"] and (runs["status"] == "ok").all()
    assert runs["plant.m2"].nunique() == 2


def test_tune_tunes_the_plugins_gains(plugin, tmp_path):
    env, fmus = plugin
    tune = tmp_path / "tdc_tune.toml"
    tune.write_text('controllers = ["tdc"]\ntrials = 4\nsampler = "random"\nseed = 5\n'
                    '[train]\nscenarios = ["sine"]\nstop_time = 2.5\n'
                    '[space.tdc]\n"controller.K_p[1]" = { factor = [0.5, 2] }\n'
                    '"controller.K_d[1]" = { factor = [0.5, 2] }\n')
    proc = cli(env, "tune", str(tune), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmus), "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    trials = read_csv(tmp_path / "out" / "trials.csv")
    tuned = trials[trials["search"] != "table1"]
    assert len(tuned) == 4 and (tuned["controller"] == "tdc").all() and (tuned["status"] == "ok").all()
    assert tuned["controller.K_p[1]"].between(50.0, 200.0).all() and tuned["controller.K_p[1]"].nunique() == 4
    assert (tmp_path / "out" / "pareto.csv").is_file() and (tmp_path / "out" / "REPORT.md").is_file()
