"""The numbers of a study's SUMMARY.md (master.study_report) on synthetic runs.csv tables with known answers:
quantiles against the statistics module and a hand computation, Spearman's rho against scipy, Sobol indices
against the closed form of an analytic model. The tables are built from real expanded study files
(master.study_file), so the report reads them exactly as it reads a study's runs.csv."""
from __future__ import annotations

import math
import statistics

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from master.results.metrics import METRIC_NAMES
from master.studies.report import influence, sobol_indices, summary_rows, write_report
from master.studies.spec import parse_study
from master.studies.study import columns_of
from tests.master.planned import runs_of

RMS = "rms_e_steady"


def runs_table(study, values, status=lambda spec: "ok") -> pd.DataFrame:
    """A runs.csv table of ``study``: ``values(spec)`` gives (rms_e_steady[1], rms_e_steady[2]) of each run."""
    rows = []
    for spec in runs_of(study):
        st = status(spec)
        rms1, rms2 = values(spec) if st != "failed" else (math.nan, math.nan)
        rows.append({"run_id": spec["run_id"], "controller": spec["controller"], "scenario": spec["scenario"],
                     **spec["varied"], "status": st, "message": "" if st == "ok" else st, "wall_s": 0.1,
                     **dict.fromkeys(METRIC_NAMES, math.nan), f"{RMS}[1]": rms1, f"{RMS}[2]": rms2})
    return pd.DataFrame(rows, columns=columns_of(study))


def summary_table(text: str, head: str) -> list[list[str]]:
    """The cells of the markdown table whose header line starts with ``head``."""
    lines = text.splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith(head))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def g(v: float) -> str:
    return f"{v:.3g}"


# ------------------------------------------------------------------ quantiles
QUANTILE_STUDY = {"controllers": ["pid1", "tde_smc"], "scenarios": ["sine", "triangle"], "stop_time": 3.0,
                  "monte_carlo": {"samples": 12, "seed": 5,
                                  "plant": {"m2": {"uniform": [0.8, 1.2], "relative": True}}}}
HAND = [7, 2, 10, 4, 1, 9, 3, 6, 8, 5]  # pid1 on the sine: the ok runs' RMS error of joint 1 (samples 0..9)


def quantile_values(spec):
    s, cell = spec["sample"], (spec["controller"], spec["scenario"])
    if cell == ("pid1", "sine"):
        if s == 11:
            return 1e6, 1e6  # a diverged run: its (huge) values must not count
        return float(HAND[s]), 10.0 * HAND[s]
    rng = np.random.default_rng([len(spec["controller"]), len(spec["scenario"]), s])
    return float(rng.lognormal(-8, 1)), float(rng.lognormal(-9, 2))


def quantile_status(spec):
    if spec["controller"] == "pid1" and spec["scenario"] == "sine":
        return {10: "failed", 11: "diverged"}.get(spec["sample"], "ok")
    return "failed" if spec["sample"] in (0, 4) else "diverged" if spec["sample"] == 7 else "ok"


@pytest.fixture(scope="module")
def quantile_case(tmp_path_factory):
    study = parse_study(QUANTILE_STUDY, "quantiles.toml")
    df = runs_table(study, quantile_values, quantile_status)
    out = tmp_path_factory.mktemp("quantiles")
    write_report(df, study, out)
    return study, df, (out / "SUMMARY.md").read_text()


def test_the_quantiles_of_a_hand_computed_cell(quantile_case):
    study, df, _ = quantile_case
    row = next(r for r in summary_rows(df, study) if (r["controller"], r["scenario"]) == ("pid1", "sine"))
    assert (row["runs"], row["failed"], row["diverged"]) == (12, 1, 1)
    # the ok runs of joint 1 sorted: 1, 2, ..., 10 (n = 10); quantile p at position h = (n - 1) p of the sorted
    # values, linear between neighbours (Hyndman and Fan's definition 7):
    #   median: h = 4.5 -> 5 + 0.5 * (6 - 5) = 5.5
    #   p90:    h = 8.1 -> 9 + 0.1 * (10 - 9) = 9.1
    #   max:    10
    assert row["median[1]"] == pytest.approx(5.5, rel=1e-15)
    assert row["p90[1]"] == pytest.approx(9.1, rel=1e-15)
    assert row["max[1]"] == 10.0
    assert (row["median[2]"], row["p90[2]"], row["max[2]"]) == pytest.approx((55.0, 91.0, 100.0), rel=1e-15)


def test_the_quantiles_of_every_cell_agree_with_the_statistics_module(quantile_case):
    study, df, _ = quantile_case
    rows = summary_rows(df, study)
    assert [(r["controller"], r["scenario"]) for r in rows] == [
        ("pid1", "sine"), ("pid1", "triangle"), ("tde_smc", "sine"), ("tde_smc", "triangle")]
    for r in rows:
        specs = [s for s in runs_of(study) if (s["controller"], s["scenario"]) == (r["controller"], r["scenario"])]
        ok = [s for s in specs if quantile_status(s) == "ok"]
        assert r["runs"] == len(specs)
        assert r["failed"] == sum(quantile_status(s) == "failed" for s in specs)
        assert r["diverged"] == sum(quantile_status(s) == "diverged" for s in specs)
        for j in (1, 2):
            x = [quantile_values(s)[j - 1] for s in ok]
            deciles = statistics.quantiles(x, n=10, method="inclusive")  # the 9 cut points p = 0.1 .. 0.9
            assert r[f"median[{j}]"] == pytest.approx(statistics.median(x), rel=1e-12)
            assert r[f"p90[{j}]"] == pytest.approx(deciles[8], rel=1e-12)
            assert r[f"p90[{j}]"] != pytest.approx(deciles[0], rel=1e-6)  # p90, not p10
            assert r[f"max[{j}]"] == max(x)


def test_summary_md_prints_the_shares_and_quantiles_in_their_columns(quantile_case):
    study, df, text = quantile_case
    table = summary_table(text, "| controller | scenario | runs | failed | diverged | median[1] |")
    assert table[0] == ["pid1", "sine", "12", "8.3 %", "8.3 %", "5.5", "9.1", "10", "55", "91", "100"]
    for cells, r in zip(table, summary_rows(df, study)):
        n = r["runs"]
        assert cells[:5] == [r["controller"], r["scenario"], str(n), f"{100 * r['failed'] / n:.1f} %",
                             f"{100 * r['diverged'] / n:.1f} %"]
        assert cells[5:] == [g(r[f"{k}[{j}]"]) for j in (1, 2) for k in ("median", "p90", "max")]


def test_a_cell_without_ok_runs_has_empty_quantiles(quantile_case):
    study, df, _ = quantile_case
    cell = (df["controller"] == "tde_smc") & (df["scenario"] == "sine")
    df = df.assign(status=np.where(cell, "failed", df["status"]))
    row = next(r for r in summary_rows(df, study) if (r["controller"], r["scenario"]) == ("tde_smc", "sine"))
    assert row["failed"] == 12 and all(math.isnan(row[f"{k}[{j}]"]) for j in (1, 2) for k in ("median", "p90", "max"))


# ------------------------------------------------------------------ Spearman
SPEARMAN_STUDY = {"controllers": ["pid1", "tde_smc"], "scenarios": ["sine"], "stop_time": 3.0,
                  "monte_carlo": {"samples": 40, "seed": 9,
                                  "plant": {"m2": {"uniform": [0.8, 1.2], "relative": True},
                                            "F_c[1]": {"normal": [5.0, 0.5]}}}}


def spearman_values(spec):
    m2, fc = spec["varied"]["plant.m2"], spec["varied"]["plant.F_c[1]"]
    if spec["controller"] == "pid1":
        return math.exp(-3.0 * m2), m2 ** 2  # joint 1 falls with m2, joint 2 rises: rho = -1 and +1 exactly
    rng = np.random.default_rng(spec["sample"])
    # values rounded to a few levels (ties) that depend on F_c[1] and on noise
    return round(fc + rng.normal(0, 0.3), 1), float(rng.integers(0, 4)) + 0.1 * (m2 > 1.0)


def spearman_status(spec):
    return "failed" if spec["sample"] in (3, 30) else "diverged" if spec["sample"] == 12 else "ok"


@pytest.fixture(scope="module")
def spearman_case(tmp_path_factory):
    study = parse_study(SPEARMAN_STUDY, "spearman.toml")
    df = runs_table(study, spearman_values, spearman_status)
    out = tmp_path_factory.mktemp("spearman")
    write_report(df, study, out)
    return study, df, (out / "SUMMARY.md").read_text()


def test_spearman_signs_of_monotone_relations(spearman_case):
    study, df, _ = spearman_case
    rho = {(r["controller"], r["parameter"]): r for r in influence(df, study)}
    assert rho[("pid1", "plant.m2")]["rho[1]"] == pytest.approx(-1.0, abs=1e-12)
    assert rho[("pid1", "plant.m2")]["rho[2]"] == pytest.approx(1.0, abs=1e-12)


def test_spearman_rho_agrees_with_scipy_over_the_ok_runs(spearman_case):
    study, df, _ = spearman_case
    rows = influence(df, study)
    assert len(rows) == 4  # 2 controllers x 1 scenario x 2 parameters
    for r in rows:
        ok = [s for s in runs_of(study) if s["controller"] == r["controller"] and spearman_status(s) == "ok"]
        x = [s["varied"][r["parameter"]] for s in ok]
        for j in (1, 2):
            y = [spearman_values(s)[j - 1] for s in ok]
            expected = stats.spearmanr(x, y).statistic  # ties get their average rank
            assert r[f"rho[{j}]"] == pytest.approx(expected, abs=1e-12), (r, j)
    strong = next(r for r in rows if (r["controller"], r["parameter"]) == ("tde_smc", "plant.F_c[1]"))
    assert strong["rho[1]"] > 0.5  # the rounded noisy F_c[1] still ranks with F_c[1]


def test_spearman_is_undefined_for_a_constant_or_too_short_sample(spearman_case):
    study, df, _ = spearman_case
    flat = df.assign(**{f"{RMS}[2]": 1.0})
    assert all(math.isnan(r["rho[2]"]) for r in influence(flat, study))
    few = df.iloc[[0, 1, 40, 41]]  # two ok runs per controller
    assert all(math.isnan(r["rho[1]"]) for r in influence(few, study))


def test_summary_md_lists_the_influences_strongest_first(spearman_case):
    study, df, text = spearman_case
    table = summary_table(text, "| controller | scenario | parameter | rho[1] | rho[2] |")
    expected = {(r["controller"], r["parameter"]): r for r in influence(df, study)}
    assert table[0] == ["pid1", "sine", "plant.m2", "-1", "1", ""]
    assert [c[0] for c in table] == ["pid1", "pid1", "tde_smc", "tde_smc"]
    for cells in table:
        r = expected[(cells[0], cells[2])]
        assert cells[3:] == [g(r["rho[1]"]), g(r["rho[2]"]), ""]
    for a, b in ((table[0], table[1]), (table[2], table[3])):
        assert abs(float(a[3])) >= abs(float(b[3]))


# ------------------------------------------------------------------ Sobol
# Y = X1 + X1 X2 with X1, X2 independent and uniform on [-1, 1] (mean 0, variance 1/3):
#   V = Var(X1) + Var(X1 X2) = 1/3 + E[X1^2] E[X2^2] = 1/3 + 1/9 = 4/9 (the covariance E[X1^2 X2] is 0)
#   E[Y | X1] = X1       -> V1 = 1/3, S1_1 = (1/3) / (4/9) = 3/4
#   E[Y | X2] = 0        -> V2 = 0,   S1_2 = 0
#   ST_1 = 1 - Var(E[Y | X2]) / V = 1;  ST_2 = 1 - Var(E[Y | X1]) / V = 1 - 3/4 = 1/4
# The report analyses log10 of the steady RMS error, so the runs' error is 10^Y. X_i = (F_v[i] - 5) / 3.
SOBOL_EXACT = {"plant.F_v[1]": (0.75, 1.0), "plant.F_v[2]": (0.0, 0.25)}
# SALib's estimators at N = 256 (1024 model runs) missed these values by at most 0.05 over 50 seeds
SOBOL_TOL = 0.08
SOBOL_STUDY = {"controllers": ["pid1", "tde_smc"], "scenarios": ["sine"], "stop_time": 3.0,
               "monte_carlo": {"samples": 256, "seed": 4, "sampling": "sobol",
                               "plant": {"F_v[1]": {"uniform": [2.0, 8.0]}, "F_v[2]": {"uniform": [2.0, 8.0]}}}}


def sobol_values(spec):
    x1 = (spec["varied"]["plant.F_v[1]"] - 5.0) / 3.0
    x2 = (spec["varied"]["plant.F_v[2]"] - 5.0) / 3.0
    return 10.0 ** (x1 + x1 * x2), 1.0


@pytest.fixture(scope="module")
def sobol_case(tmp_path_factory):
    pytest.importorskip("SALib")
    study = parse_study(SOBOL_STUDY, "sobol.toml")
    failed = runs_of(study)[-1]["run_id"]  # one failed run of tde_smc: its cell has no indices
    assert runs_of(study)[-1]["controller"] == "tde_smc"
    df = runs_table(study, sobol_values, lambda s: "failed" if s["run_id"] == failed else "ok")
    out = tmp_path_factory.mktemp("sobol")
    write_report(df, study, out)
    return study, df, (out / "SUMMARY.md").read_text()


def test_sobol_indices_of_an_analytic_model(sobol_case):
    study, df, _ = sobol_case
    rows = sobol_indices(df, study)
    assert [(r["controller"], r["parameter"]) for r in rows] == [("pid1", "plant.F_v[1]"), ("pid1", "plant.F_v[2]")]
    for r in rows:
        s1, st = SOBOL_EXACT[r["parameter"]]
        assert r["S1"] == pytest.approx(s1, abs=SOBOL_TOL), r
        assert r["ST"] == pytest.approx(st, abs=SOBOL_TOL), r


def test_summary_md_prints_the_sobol_indices(sobol_case):
    study, df, text = sobol_case
    table = summary_table(text, "| controller | scenario | parameter | S1 | ST |")
    assert table == [[r["controller"], r["scenario"], r["parameter"], g(r["S1"]), g(r["ST"])]
                     for r in sobol_indices(df, study)]


# ------------------------------------------------------------------ a grid study
@pytest.mark.parametrize("values", [[1.0, 1.5], [1.0, 1.25, 1.5]])
def test_a_grid_study_draws_the_error_against_its_parameter_and_says_why_a_rho_is_empty(tmp_path, values):
    study = parse_study({"controllers": ["pid1", "tde_smc"], "scenarios": ["sine"], "stop_time": 3.0,
                         "grid": {"plant": {"m2": values}}}, "grid.toml")
    df = runs_table(study, lambda spec: (1e-3 * spec["varied"]["plant.m2"], 2e-3))  # joint 2 constant
    paths = write_report(df, study, tmp_path)
    assert tmp_path / "steady_rms_vs_plant.m2.png" in paths and (tmp_path / "steady_rms_vs_plant.m2.png").is_file()
    text = (tmp_path / "SUMMARY.md").read_text()
    assert 'Sobol indices: computed for a Monte Carlo study with sampling = "sobol"' in text and "is a grid" in text
    if len(values) == 2:  # 2 runs per controller: no rho, and the note says why
        table = summary_table(text, "| controller | scenario | parameter | rho[1] | rho[2] | note |")
        assert table[0] == ["pid1", "sine", "plant.m2", "", "",
                            "2 ok run(s) with a steady-phase error: Spearman's rho needs at least 3"]
    else:
        table = summary_table(text, "| controller | scenario | parameter | rho[1] | rho[2] | note |")
        assert table[0] == ["pid1", "sine", "plant.m2", "1", "", "joint 2: the error takes one value in these runs"]


def test_a_study_of_two_runs_says_why_nothing_is_ranked(tmp_path):
    study = parse_study({"controllers": ["pid1"], "scenarios": ["sine"], "stop_time": 3.0,
                         "grid": {"plant": {"m2": [1.0, 1.5]}}}, "two.toml")
    write_report(runs_table(study, lambda spec: (1e-3, 2e-3)), study, tmp_path)
    assert "Influence of the parameters: not ranked: Spearman's rank correlation needs at least 3 runs per " \
           "controller and scenario, and this study has 2 run(s)." in (tmp_path / "SUMMARY.md").read_text()
