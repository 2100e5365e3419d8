"""`cable-cosim compare` on a short horizon: every file, and metrics recomputed from the CSVs."""
from __future__ import annotations

import json
import math
import re
from importlib import metadata

import numpy as np
import pandas as pd
import pytest

from master.cli.main import main
from master.results.metrics import METRIC_COLUMNS
from master.studies.compare import SCENARIOS_ORDER, paper_controllers
from master.studies.compare_report import FIGURES

pytestmark = pytest.mark.fmu
STOP = 2.5  # s: long enough for a steady phase (t > 2 s)


@pytest.fixture(scope="module")
def compare_dir(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    rc = main(["compare", "--stop-time", str(STOP), "--out", str(out), "--fmu-dir", str(fmu_dir), "--jobs", "2"])
    assert rc == 0
    return out


def test_every_file_is_written(compare_dir):
    for s in SCENARIOS_ORDER:
        for c in paper_controllers():
            df = pd.read_csv(compare_dir / f"{s}_{c}.csv")
            assert len(df) == int(round(STOP / 1e-3)) + 1 and df.columns[0] == "time"
            assert json.loads((compare_dir / f"{s}_{c}.json").read_text())["status"] == "ok"
        for num in FIGURES[s]:
            pngs = list(compare_dir.glob(f"fig{num:02d}_{s}_*.png"))
            assert len(pngs) == 1 and pngs[0].stat().st_size > 5000, (num, pngs)
    for name in ("metrics.csv", "metrics.md", "REPORT.md", "compare.json"):
        assert (compare_dir / name).stat().st_size > 100
    summary = json.loads((compare_dir / "compare.json").read_text())
    assert summary["versions"]["cable-cosim"] == metadata.version("cable-cosim")
    units = json.loads((compare_dir / "metrics.units.json").read_text())["units"]
    assert list(units) == list(pd.read_csv(compare_dir / "metrics.csv").columns)
    assert (units["scenario"], units["joint"], units["rms_e_steady"], units["t_reach"], units["chattering"]) \
        == (None, None, "rad", "s", "N.m")
    assert units["k_hat_max"] == "rad/s2 for pid_fontsm, rad/s for pid_nftsm"  # the laws' k_hat outputs
    report = (compare_dir / "REPORT.md").read_text()
    assert "smallest steady-phase tracking error" in report and "singular element" in report
    header = next(line for line in report.splitlines() if line.startswith("| scenario |"))
    for name in METRIC_COLUMNS:  # every metric with its unit in the table header, and defined
        assert re.search(rf"\| {name} \[[^\]]+\] \|", header), name
        assert re.search(rf"^- `{name}` \[[^\]]+\]: \w", report, re.M), name


def _independent_metrics(df: pd.DataFrame, joint: int, m_bar: float | None) -> dict:
    """The metric definitions of the issue, written again here from the CSV columns."""
    t = df["time"].to_numpy()
    e = df[f"reference.qd[{joint}]"].to_numpy() - df[f"plant.q[{joint}]"].to_numpy()
    tau = df[f"controller.tau[{joint}]"].to_numpy()
    st = t > 2.0
    out = {
        "rms_e": math.sqrt(float(np.sum(e ** 2)) / len(e)),
        "rms_e_steady": math.sqrt(float(np.sum(e[st] ** 2)) / st.sum()),
        "max_abs_e_steady": float(np.abs(e[st]).max()),
        "t_reach": float(t[np.argmax(np.abs(e) < 0.01)]) if (np.abs(e) < 0.01).any() else None,
        "rms_tau": math.sqrt(float(np.sum(tau ** 2)) / len(tau)),
        "max_abs_tau": float(np.abs(tau).max()),
        "rms_tau_steady": math.sqrt(float(np.sum(tau[st] ** 2)) / st.sum()),
        "max_abs_tau_steady": float(np.abs(tau[st]).max()),
        "chattering": math.sqrt(float(np.sum((tau[1:] - tau[:-1]) ** 2)) / (len(tau) - 1)),
    }
    if f"controller.k_hat[{joint}]" in df:
        out["k_hat_final"] = float(df[f"controller.k_hat[{joint}]"].iloc[-1])
        out["k_hat_max"] = float(df[f"controller.k_hat[{joint}]"].max())
    if m_bar is not None:
        err = tau - m_bar * df[f"plant.ddq[{joint}]"].to_numpy() - df[f"controller.H_hat[{joint}]"].to_numpy()
        out["tde_err_max"] = float(np.abs(err).max())
        out["tde_err_rms_steady"] = math.sqrt(float(np.sum(err[st] ** 2)) / st.sum())
    if f"controller.singular_term[{joint}]" in df:
        sg = df[f"controller.singular_term[{joint}]"].to_numpy()
        out["singular_max"] = float(sg.max())
        out["singular_gt_10"] = int((sg > 10).sum())
        out["singular_gt_100"] = int((sg > 100).sum())
    return out


def test_metrics_agree_with_a_recomputation_from_the_csvs(compare_dir):
    table = pd.read_csv(compare_dir / "metrics.csv")
    assert len(table) == len(SCENARIOS_ORDER) * len(paper_controllers()) * 2
    for _, row in table.iterrows():
        df = pd.read_csv(compare_dir / f"{row.scenario}_{row.controller}.csv")
        meta = json.loads((compare_dir / f"{row.scenario}_{row.controller}.json").read_text())
        m_bar = meta["parameters"]["controller"].get(f"M_bar[{row.joint}]") \
            if row.controller in ("pid_fontsm", "pid_nftsm", "tde_smc") else None
        expected = _independent_metrics(df, int(row.joint), m_bar)
        for key, value in expected.items():
            assert row[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (row.scenario, row.controller, key)
        for key in ("k_hat_final", "tde_err_max", "singular_max"):
            if key not in expected:
                assert pd.isna(row[key]), (row.controller, key)


def test_adaptive_gains_behave_as_designed(compare_dir):
    for s in SCENARIOS_ORDER:
        van = pd.read_csv(compare_dir / f"{s}_pid_nftsm.csv")
        ours = pd.read_csv(compare_dir / f"{s}_pid_fontsm.csv")
        for j in (1, 2):
            k = van[f"controller.k_hat[{j}]"].to_numpy()
            assert np.all(np.diff(k) >= 0) and k[-1] > k[0]  # Van: non-decreasing, grows
            kp = ours[f"controller.k_hat[{j}]"].to_numpy()
            assert kp.min() >= 1.0 and kp.max() <= 10.0  # ours: within [k1min, k1max]
            assert np.any(np.diff(kp) < 0)  # and it does decrease
