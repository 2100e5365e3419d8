"""The numbers of a tune's report on synthetic trials: fronts against a brute-force filter, the normalised
hypervolume against a hand computation, the budget winners and a search's front dominated by another's."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest

from master.studies.tune_file import parse_tune
from master.studies.tune_fronts import best_under, dominated_front, first_trials, front, scale, volume_curve
from master.studies.tune_report import _budget_winners_settled, summary

ACC, EFFORT = "sum(rms_e_steady)", "max(max_abs_tau)"


def tune(constraint: float | None = 1000.0):
    data = {"controllers": ["pid1", "tde_smc"], "trials": 10, "train": {"scenarios": ["sine"], "stop_time": 2.5},
            "space": {"pid1": {"controller.K_p[1]": {"factor": [0.1, 10]}},
                      "tde_smc": {"controller.K[1]": {"factor": [0.1, 10]}}}}
    if constraint is not None:
        data["constraint"] = [{"metric": "max_abs_tau", "joints": "max", "max": constraint}]
    return parse_tune(data)


def trials(rows):
    """trials.csv's columns that the report reads: (controller, search, trial, feasible, accuracy, effort)."""
    return pd.DataFrame(rows, columns=["controller", "search", "trial", "feasible", ACC, EFFORT])


def brute_front(df, controller):
    """The definition: a feasible point with both objectives defined that no other such point dominates."""
    sub = df[(df["controller"] == controller) & (df["search"] != "table1") & df["feasible"]]
    sub = sub[sub[ACC].notna() & sub[EFFORT].notna()]
    pts = list(zip(sub["trial"], sub[ACC], sub[EFFORT]))
    return {t for t, a, e in pts
            if not any(a2 <= a and e2 <= e and (a2 < a or e2 < e) for _, a2, e2 in pts)}


def test_the_front_is_the_brute_force_non_dominated_set_of_the_feasible_trials():
    rng = np.random.default_rng(4)
    rows = []
    for c, (k, search) in itertools.product(("pid1", "tde_smc"), enumerate(["nsga2/seed=1", "tpe/seed=1"])):
        for i in range(60):
            acc = float(rng.choice([rng.lognormal(-5, 1), 0.01]))  # ties in accuracy
            effort = float(rng.integers(50, 120)) if i % 3 else float(rng.uniform(50, 900))  # ties in effort
            rows.append([c, search, 100 * k + i, bool(rng.random() > 0.2), acc if i % 17 else np.nan, effort])
        rows.append([c, search, 999 + k, True, np.nan, 1.0])  # the least effort, but no accuracy: not a front point
        rows.append([c, "table1", 0, True, 1e-9, 1.0])  # dominates everything, and is never on the front
    df = trials(rows)
    objectives = tune().objectives
    for c in ("pid1", "tde_smc"):
        f = front(df, c, objectives)
        assert set(f["trial"]) == brute_front(df, c) and len(f) == len(set(f["trial"]))
        assert list(f[ACC]) == sorted(f[ACC])  # the most accurate first


def test_the_hypervolume_is_normalised_on_one_log_scale_and_reference_for_every_law():
    df = trials([["pid1", "nsga2/seed=1", 0, True, 1e-3, 100.0], ["pid1", "nsga2/seed=1", 1, True, 1e-2, 10.0],
                 ["pid1", "nsga2/seed=1", 2, True, 5e-2, 50.0],  # dominated
                 ["pid1", "nsga2/seed=1", 3, False, 1e-5, 5.0],  # infeasible
                 ["tde_smc", "nsga2/seed=1", 0, True, 1e-2, 100.0], ["pid1", "table1", 0, True, 1e-9, 1.0]])
    t = tune(constraint=1000.0)
    sc = scale(t, df, t.objectives)
    # ideal: the least value on any front; reference: the constraint's 1000 N.m, and 1.1 x the largest accuracy
    assert sc.ideal.tolist() == [1e-3, 10.0] and sc.reference.tolist() == [pytest.approx(1.1e-2), 1000.0]
    za = (math.log10(1e-2) - math.log10(1e-3)) / (math.log10(1.1e-2) - math.log10(1e-3))
    zt = (math.log10(100.0) - math.log10(10.0)) / (math.log10(1000.0) - math.log10(10.0))  # = 0.5
    # pid1's front: z = (0, zt) and (za, 0); the union of their boxes up to (1, 1)
    pid1 = (1 - 0) * (1 - zt) + (1 - za) * (1 - 0) - (1 - za) * (1 - zt)
    tde = (1 - za) * (1 - zt)  # its one point, z = (za, zt)
    s = summary(t, df)[0]
    assert s["laws"]["pid1"]["hypervolume"] == pytest.approx(pid1, rel=1e-12)
    assert s["laws"]["tde_smc"]["hypervolume"] == pytest.approx(tde, rel=1e-12)
    assert s["laws"]["pid1"]["front_points"] == 2 and s["reference"][1] == 1000.0
    # without a constraint the effort's reference is 1.1 x the largest effort on a front
    assert scale(tune(None), df, t.objectives).reference.tolist() == [pytest.approx(1.1e-2), pytest.approx(110.0)]
    curve = volume_curve(df, "pid1", "nsga2/seed=1", t.objectives, sc)
    assert [n for n, _ in curve] == [1, 2, 3, 4] and curve[-1][1] == pytest.approx(pid1, rel=1e-12)
    assert curve[0][1] == pytest.approx((1 - 0) * (1 - zt), rel=1e-12)  # trial 0 alone


def test_the_most_accurate_trial_under_a_budget():
    df = trials([["pid1", "s/seed=1", 0, True, 1e-3, 600.0], ["pid1", "s/seed=1", 1, True, 1e-2, 240.0],
                 ["pid1", "s/seed=1", 2, True, 1e-2, 200.0], ["pid1", "s/seed=1", 3, False, 1e-4, 100.0],
                 ["pid1", "table1", 0, True, 1e-5, 10.0]])
    objectives = tune().objectives
    assert best_under(df, "pid1", objectives, None)["trial"] == 0
    assert best_under(df, "pid1", objectives, 250.0)["trial"] == 2  # equal accuracy: the least effort
    assert best_under(df, "pid1", objectives, 150.0) is None  # the infeasible and Table 1 points do not count


def test_a_front_dominated_by_another():
    b = np.array([[1.0, 5.0], [2.0, 3.0]])
    assert dominated_front(np.array([[1.5, 5.0], [2.0, 3.0]]), b)
    assert not dominated_front(b, b)  # equal fronts
    assert not dominated_front(np.array([[0.5, 9.0], [3.0, 3.0]]), b)  # one point that b does not reach
    assert not dominated_front(np.zeros((0, 2)), b)


def test_first_trials_keeps_each_searchs_first_counted_trials_and_the_refused_drawn_before_them():
    df = pd.DataFrame({"controller": ["pid1"] * 6 + ["tde_smc"] * 2,
                       "search": ["s/seed=1"] * 6 + ["table1", "s/seed=1"],
                       "trial": [5, 0, 1, 2, 3, 4, 0, 0],
                       "status": ["ok", "ok", "refused", "ok", "ok", "diverged", "ok", "ok"]})
    # pid1 counts 5 trials (0, 2, 3, 4, 5): half of them is 3 (ceil 2.5), up to trial 3 with the refused 1 before it
    assert sorted(first_trials(df, 0.5).query("controller == 'pid1'")["trial"]) == [0, 1, 2, 3]
    assert sorted(first_trials(df, 0.2).query("controller == 'pid1'")["trial"]) == [0]
    assert len(first_trials(df, 1.0)) == len(df)
    assert set(first_trials(df, 0.01).query("controller == 'tde_smc'")["search"]) == {"table1", "s/seed=1"}


def test_the_report_says_when_a_budgets_winner_changed_in_the_last_third():
    t = parse_tune({"controllers": ["pid1", "tde_smc"], "trials": 9, "train": {"scenarios": ["sine"], "stop_time": 2.5},
                    "space": {"pid1": {"controller.K_p[1]": {"factor": [0.1, 10]}},
                              "tde_smc": {"controller.K[1]": {"factor": [0.1, 10]}}},
                    "report": {"budgets": {EFFORT: [100.0, 300.0]}}})
    rows = []
    for i in range(9):
        # within 100: pid1 leads until tde_smc's last trial beats it; within 300 pid1 leads throughout (its
        # trial 100, 1e-4 at 250, comes in the second half); its infeasible trials (1e-9) never count
        rows.append(["pid1", "nsga2/seed=1", i, True, 1e-2 - 1e-4 * i, 90.0])
        rows.append(["pid1", "nsga2/seed=1", 100 + i, True, 1e-4, 250.0] if i == 0 else
                    ["pid1", "nsga2/seed=1", 100 + i, False, 1e-9, 250.0])
        rows.append(["tde_smc", "nsga2/seed=1", i, True, 5e-3 if i == 8 else 2e-2, 80.0])
    df = trials(rows)
    lines = _budget_winners_settled(t, df, t.objectives)
    table = {line.split(" | ")[0].strip("| "): line.split(" | ")[1:] for line in lines if line.startswith("| 1")
             or line.startswith("| 3")}
    # pid1's best within 100: 1e-2 - 8e-4 = 9.2e-3; tde_smc's 5e-3 arrives with its 9th trial
    assert table["100"][:3] == ["pid1", "pid1", "tde_smc"] and table["100"][4].startswith("**no**")
    assert float(table["100"][3].split()[0]) == pytest.approx(100 * (9.2e-3 / 5e-3 - 1), rel=1e-3)
    assert table["300"][:3] == ["pid1", "pid1", "pid1"] and table["300"][4].startswith("yes")
    assert float(table["300"][3].split()[0]) == pytest.approx(100 * (5e-3 / 1e-4 - 1), rel=1e-3)
