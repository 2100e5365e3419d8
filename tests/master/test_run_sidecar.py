"""The JSON sidecar of a real ``cable-cosim run``: every key and its type, the versions of the packages the
results depend on, the timing of each phase and the summary metrics, each checked against an independent
source (the FMUs' model descriptions, importlib.metadata, the run's CSV)."""
from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from master.cosim import RunConfig
from master.metrics import joint_metrics
from master.results import read_csv

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
STEM = "sine_pid_fontsm"
PACKAGES = ("cable-cosim", "fmpy", "pythonfmu", "numpy", "pandas", "pyarrow")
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
    types = {"status": str, "message": str, "fmu_log": str, "csv": str, "rows": int, "time_reached_s": float,
             "config": dict, "controller_fmu": str, "parameters": dict, "versions": dict, "timing": dict,
             "metrics": dict}
    assert set(meta) == set(types)
    for key, kind in types.items():
        assert type(meta[key]) is kind, (key, meta[key])
    assert (meta["status"], meta["message"], meta["fmu_log"]) == ("ok", "", "")
    assert meta["csv"] == f"{STEM}.csv" and (out / meta["csv"]).is_file()
    assert meta["rows"] == 501 == len(read_csv(out / meta["csv"]))
    assert meta["time_reached_s"] == 0.5
    assert meta["controller_fmu"] == "PidFontsm.fmu"


def test_the_config_is_the_run_config_given(sidecar, fmu_dir):
    meta, _ = sidecar
    cfg = meta["config"]
    assert set(cfg) == {f.name for f in dataclasses.fields(RunConfig)}
    assert cfg == {"controller": "pid_fontsm", "scenario": "sine", "stop_time": 0.5, "step": 0.001,
                   "tde_delay_steps": 1, "coupling": "gauss-seidel", "overrides": {}, "fmu_dir": str(fmu_dir),
                   "divergence_limit": 100.0, "progress": False}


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
    meta, out = sidecar
    metrics = meta["metrics"]
    names = ("rms_e_steady", "rms_e_all", "max_abs_e_steady", "max_abs_tau")
    assert set(metrics) == {f"{m}[{i}]" for m in names for i in (1, 2)}
    table = {k: v.to_numpy() for k, v in read_csv(out / meta["csv"]).items()}
    for i in (1, 2):
        m = joint_metrics(table, i, None)
        assert metrics[f"rms_e_steady[{i}]"] is None and metrics[f"max_abs_e_steady[{i}]"] is None  # 0.5 s < 2 s
        assert metrics[f"rms_e_all[{i}]"] == pytest.approx(m["rms_e"], rel=1e-12)
        assert metrics[f"max_abs_tau[{i}]"] == m["max_abs_tau"]
        e = table[f"reference.qd[{i}]"] - table[f"plant.q[{i}]"]
        assert metrics[f"rms_e_all[{i}]"] == pytest.approx(float(np.sqrt(np.mean(e ** 2))), rel=1e-12)
        assert metrics[f"rms_e_all[{i}]"] > 0 and metrics[f"max_abs_tau[{i}]"] > 0
