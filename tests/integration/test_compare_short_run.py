"""compare with non-default settings and runs too short for a steady phase: REPORT.md states the settings, judges
nothing it has no data for, names the figure of every claim; the runs' files keep the output options while the
metrics are the full-rate runs'; another comparison's folder needs --force."""
from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from master.cli.main import main
from master.config import RunSpec
from master.results.metrics import metrics_of
from master.studies.compare import SCENARIOS_ORDER, paper_controllers, scenario_figures

pytestmark = pytest.mark.fmu
SETTINGS = ["--stop-time", "1", "--step", "0.002", "--tde-delay-steps", "2", "--coupling", "jacobi"]


@pytest.fixture(scope="module")
def short(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("compare-short")
    rc = main(["compare", *SETTINGS, "--out", str(out), "--fmu-dir", str(fmu_dir), "--jobs", "2", "--no-plot",
               "--format", "parquet", "--variables", "plant.q", "controller.tau", "--output-interval", "0.01"])
    assert rc == 0
    return out, (out / "REPORT.md").read_text()


def test_the_header_states_the_settings_of_the_runs(short):
    _, report = short
    assert "1 s per run, h = 2 ms, L = 2 steps, Jacobi coupling, Table 1 parameters unchanged." in report
    assert "(not drawn: `--no-plot`" in report


def test_no_verdict_without_a_steady_phase(short):
    _, report = short
    for s in SCENARIOS_ORDER:
        section = report.split(f"## Simulation {'one (sine)' if s == 'sine' else 'two (triangle)'}")[1]
        section = section.split("## ")[0]
        steady = section.split("**Claim: the PIDs")[0]
        assert "- Not judged: the runs end at t = 1 s, before the steady phase (t > 2 s)." in steady
        assert "holds" not in steady and "NOT" not in steady
        pids = section.split("**Claim: the PIDs")[1].split("**Claim: Van")[0]
        assert pids.count("the worst-steady part is not judged: the runs end at t = 1 s") == 2
        assert "two worst steady RMS" not in pids
    assert "nan" not in report.replace("nan_", "")


def test_every_claim_names_its_figure(short):
    _, report = short
    claims = re.findall(r"^\*\*Claim: .*$", report, re.M)
    assert len(claims) == 10
    names = {name for s in SCENARIOS_ORDER for name, _, _ in scenario_figures(s)}
    for line in claims:
        shown = re.findall(r"`(fig\d\d_\w+\.png)`", line)
        assert shown and set(shown) <= names, line
    assert "Shown in `fig04_sine_tracking_error.png`." in claims[0]
    assert "`fig15_triangle_van_singular.png` and `fig16_triangle_van_singular_zoom.png`" in report


def test_overshoot_is_named_only_for_a_negative_minimum(short):
    _, report = short
    for line in re.findall(r"^- PID \d, joint 1, .*$", report, re.M):
        low = float(re.search(r"min e = (-?[\d.e+-]+) rad", line).group(1))
        assert ("overshoot below zero" in line) == (low < 0) and ("no overshoot below zero" in line) == (low >= 0)


def test_the_files_keep_the_output_options_and_the_metrics_are_the_full_rate_runs(short, fmu_dir):
    out, _ = short
    table = pq.read_table(out / "sine_pid1.parquet")
    assert table.column_names == ["time", "plant.q[1]", "plant.q[2]", "controller.tau[1]", "controller.tau[2]"]
    assert table.num_rows == 101 and table["time"].to_numpy()[1] == 0.01  # every 5th step of 2 ms
    assert sorted(p.name for p in out.glob("*.csv")) == ["metrics.csv"]
    spec = RunSpec(controller="pid_nftsm", scenario="triangle", stop_time=1.0, step=0.002, tde_delay_steps=2,
                   coupling="jacobi")
    from master import run

    expected = metrics_of(run(spec, fmu_dir))
    metrics = pd.read_csv(out / "metrics.csv")
    row = metrics[(metrics.scenario == "triangle") & (metrics.controller == "pid_nftsm") & (metrics.joint == 2)]
    for name in ("rms_e", "chattering", "singular_gt_10", "k_hat_final", "tde_err_max"):
        assert row[name].iloc[0] == pytest.approx(expected[f"{name}[2]"], rel=1e-12), name
    summary = json.loads((out / "compare.json").read_text())
    assert summary["output"] == {"output_interval": 0.01, "variables": ["plant.q", "controller.tau"],
                                 "format": "parquet"}
    assert len(summary["results"]) == len(SCENARIOS_ORDER) * len(paper_controllers())


def test_another_comparison_in_the_folder_needs_force(short, fmu_dir, capsys):
    out, _ = short
    before = (out / "compare.json").read_bytes()
    capsys.readouterr()
    args = ["compare", *SETTINGS, "--out", str(out), "--fmu-dir", str(fmu_dir), "--jobs", "2", "--no-plot"]
    assert main(args) == 2  # the same runs, written another way: another comparison's files
    err = capsys.readouterr().err
    assert err == f"error: --out {out} holds the results of another comparison (its compare.json): choose another " \
                  "folder, or pass --force to replace them\n"
    assert (out / "compare.json").read_bytes() == before
    assert main([*args, "--stop-time", "0.05", "--force"]) == 0
    assert json.loads((out / "compare.json").read_text())["runs"][0]["stop_time"] == 0.05
    assert len(pd.read_csv(out / "sine_pid1.csv")) == 26 and not (out / "sine_pid1.parquet").exists()
    assert np.isfinite(pd.read_csv(out / "metrics.csv")["rms_e"]).all()
