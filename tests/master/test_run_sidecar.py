"""The JSON sidecar of a real ``cable-cosim run``: every key and its type, the versions of the packages the
results depend on, the timing of each phase and the summary metrics, each checked against an independent
source (the FMUs' model descriptions, importlib.metadata, the run's CSV)."""
from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from master.config import RunSpec
from master.results.csv_file import read_csv
from master.results.metrics import METRIC_NAMES
from tests.integration.stems import stem

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
STEM = stem(stop_time=0.5)
PACKAGES = ("cable-cosim", "fmpy", "pythonfmu", "pythonfmu3", "numpy", "pandas", "pyarrow")
TIMING = {"setup_s", "loop_s", "sink_s", "wall_s", "build_check_s", "csv_s", "simulated_s", "real_time_factor",
          "figure_s", "figure_draw_s"}


@pytest.fixture(scope="module")
def sidecar(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    r = subprocess.run([sys.executable, "-m", "master.cli", "run", "--stop-time", "0.5", "--fmu-dir", str(fmu_dir),
                        "--out", str(out), "--progress", "off"], env={**os.environ, "PYTHONPATH": str(ROOT)},
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads((out / f"{STEM}.json").read_text()), out


def parameters_of(fmu: Path) -> dict[str, str]:
    from fmpy import read_model_description
    return {v.name: v.start for v in read_model_description(str(fmu)).modelVariables if v.causality == "parameter"}


def test_the_top_level_keys_and_their_types(sidecar, fmu_dir):
    meta, out = sidecar
    types = {"status": str, "message": str, "fmu_log": str, "divergence": type(None), "csv": str, "rows": int,
             "time_reached_s": float, "config": dict, "run_id": str, "controller_fmu": str, "parameters": dict,
             "versions": dict, "timing": dict, "metrics": dict, "units": dict, "output": dict}
    assert set(meta) == set(types)
    for key, kind in types.items():
        assert type(meta[key]) is kind, (key, meta[key])
    assert (meta["status"], meta["message"], meta["fmu_log"]) == ("ok", "", "")
    assert meta["csv"] == f"{STEM}.csv" and (out / meta["csv"]).is_file()
    assert meta["rows"] == 501 == len(read_csv(out / meta["csv"]))
    assert meta["time_reached_s"] == 0.5
    assert meta["controller_fmu"] == "PidFontsm.fmu"
    assert meta["output"] == {"output_interval": None, "variables": None, "format": "csv"}


def test_the_config_is_the_run_config_given_and_its_id_its_hash(sidecar, fmu_dir):
    meta, _ = sidecar
    cfg = meta["config"]
    assert cfg == {"controller": "pid_fontsm", "scenario": "sine", "stop_time": 0.5, "step": 0.001,
                   "tde_delay_steps": 1, "coupling": "gauss-seidel", "overrides": {}, "divergence_limit": 100.0}
    assert meta["run_id"] == hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]
    assert RunSpec(**cfg).run_id == meta["run_id"]


def test_the_parameters_are_the_fmus_defaults(sidecar, fmu_dir):
    meta, _ = sidecar
    params = meta["parameters"]
    assert set(params) == {"plant", "controller", "reference"}
    plant = parameters_of(fmu_dir / "CablePlant.fmu")
    assert set(params["plant"]) == set(plant)
    controller = parameters_of(fmu_dir / "PidFontsm.fmu")
    assert set(params["controller"]) == set(controller) - {"sample_period"}  # set by the master from the step
    reference = parameters_of(fmu_dir / "Reference.fmu")
    assert params["reference"]["scenario"] == "sine"
    sine = {k: v for k, v in params["reference"].items() if k != "scenario"}
    assert sine and set(sine) <= set(reference)
    for given, fmu in ((params["plant"], plant), (params["controller"], controller), (sine, reference)):
        for name, value in given.items():
            assert type(value) in (int, float), (name, value)
            assert value == float(fmu[name]), (name, value, fmu[name])


def test_the_units_of_every_column_are_those_of_the_fmus_model_descriptions(sidecar, fmu_dir):
    """Every CSV column, in order, with the unit its FMU declares (read here with fmpy): the plant's, the
    controller's, the Reference FMU's (reference.*) and the TdeDelay FMU's (tde.*)."""
    from fmpy import read_model_description

    meta, out = sidecar
    declared = {}
    for component, fmu in (("plant", "CablePlant"), ("controller", "PidFontsm"), ("reference", "Reference"),
                           ("tde", "TdeDelay")):
        for v in read_model_description(str(fmu_dir / f"{fmu}.fmu")).modelVariables:
            declared[f"{component}.{v.name}"] = v.unit
    columns = list(read_csv(out / meta["csv"]).columns)
    assert list(meta["units"]) == columns
    assert meta["units"]["time"] == "s"
    assert {c: meta["units"][c] for c in columns[1:]} == {c: declared[c] for c in columns[1:]}
    assert (meta["units"]["plant.q[1]"], meta["units"]["controller.tau[2]"], meta["units"]["tde.ddq_delayed[1]"]) \
        == ("rad", "N.m", "rad/s2")


def test_versions_name_every_package_with_its_installed_version(sidecar):
    meta, _ = sidecar
    versions = meta["versions"]
    assert set(versions) == {"python", "platform", *PACKAGES}
    assert all(isinstance(v, str) and v for v in versions.values()), versions
    assert versions["python"] == platform.python_version()
    assert versions["platform"] == platform.platform()
    for pkg in PACKAGES:
        assert versions[pkg] == metadata.version(pkg), pkg


def test_the_timing_of_every_phase_is_present_and_positive(sidecar):
    meta, _ = sidecar
    timing = meta["timing"]
    assert set(timing) == TIMING
    assert all(isinstance(v, float) and v > 0 for v in timing.values()), timing
    assert timing["simulated_s"] == 0.5
    assert timing["sink_s"] < timing["loop_s"]  # the sink's time is part of the loop's
    assert timing["setup_s"] + timing["loop_s"] <= timing["wall_s"]
    assert timing["real_time_factor"] == pytest.approx(0.5 / timing["wall_s"], rel=1e-12)


def test_the_metrics_are_those_of_the_csv(sidecar):
    """Every metric of runs.csv, under the same name; recomputed here from the CSV with numpy."""
    meta, out = sidecar
    metrics = meta["metrics"]
    assert set(metrics) == set(METRIC_NAMES)
    table = {k: v.to_numpy() for k, v in read_csv(out / meta["csv"]).items()}
    m_bar = meta["parameters"]["controller"]
    for i in (1, 2):
        assert metrics[f"rms_e_steady[{i}]"] is None and metrics[f"max_abs_e_steady[{i}]"] is None  # 0.5 s < 2 s
        assert metrics[f"rms_tau_steady[{i}]"] is None and metrics[f"max_abs_tau_steady[{i}]"] is None
        e = table[f"reference.qd[{i}]"] - table[f"plant.q[{i}]"]
        tau = table[f"controller.tau[{i}]"]
        assert metrics[f"rms_e[{i}]"] == pytest.approx(float(np.sqrt(np.mean(e ** 2))), rel=1e-12)
        assert metrics[f"max_abs_tau[{i}]"] == float(np.max(np.abs(tau))) > 0
        assert metrics[f"rms_tau[{i}]"] == pytest.approx(float(np.sqrt(np.mean(tau ** 2))), rel=1e-12)
        assert metrics[f"chattering[{i}]"] == pytest.approx(float(np.sqrt(np.mean(np.diff(tau) ** 2))), rel=1e-12)
        k_hat = table[f"controller.k_hat[{i}]"]
        assert metrics[f"k_hat_final[{i}]"] == k_hat[-1] and metrics[f"k_hat_max[{i}]"] == k_hat.max()
        err = tau - m_bar[f"M_bar[{i}]"] * table[f"plant.ddq[{i}]"] - table[f"controller.H_hat[{i}]"]
        assert metrics[f"tde_err_max[{i}]"] == pytest.approx(float(np.max(np.abs(err))), rel=1e-12)
        assert metrics[f"singular_max[{i}]"] is None  # Van's law only
