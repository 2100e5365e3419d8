"""Tuning files: what they expand into, and every bad value refused up front in one line (exit 2, nothing written)."""
from __future__ import annotations

from pathlib import Path

import pytest

from master.cli.main import main
from master.studies.tune_file import load_tune, parse_tune

ROOT = Path(__file__).resolve().parents[2]
HEAD = 'controllers = ["pid1", "tde_smc"]\ntrials = 3\n[train]\nscenarios = ["sine"]\nstop_time = 2.5\n'
SPACE = ('[space.pid1]\n"controller.K_p[1]" = { factor = [0.1, 10] }\n'
         '[space.tde_smc]\n"controller.K[1]" = { log_uniform = [0.1, 10.0] }\n')


def test_the_small_tuning_file_expands_into_its_searches_and_spaces():
    tune = load_tune(ROOT / "studies" / "tune_small.toml")
    assert tune.controllers == ["tde_smc", "pid1"]
    assert [s.label for s in tune.searches] == ["nsga2/seed=1"]
    assert [o.label for o in tune.objectives] == ["sum(rms_e_steady)", "max(max_abs_tau)"]
    assert [c.label for c in tune.constraints] == ["max(max_abs_tau)<=2000"]
    k_p = next(p for p in tune.spaces["pid1"] if p.name == "controller.K_p[1]")
    assert (k_p.low, k_p.high, k_p.log) == (150.0, 15000.0, True)  # 0.1 .. 10 x Table 1's 1500 N.m/rad
    phi = next(p for p in tune.spaces["tde_smc"] if p.name == "controller.phi[2]")
    assert (phi.low, phi.high) == (pytest.approx(0.005), pytest.approx(0.5))  # Table 1: phi_2 = 0.05
    assert len(tune.table1_runs("pid1")) == 1 and tune.table1_runs("pid1")[0].spec.overrides == {}


def test_seeds_and_the_maxima_of_a_search_constraint_expand_into_one_search_each():
    data = {"controllers": ["pid1"], "trials": 4, "seeds": [1, 2], "train": {"scenarios": ["sine"], "stop_time": 2.5},
            "space": {"pid1": {"controller.K_p[1]": {"factor": [0.1, 10]}}},
            "search": [{"name": "budget", "sampler": "tpe", "seed": 7, "trials": 5,
                        "objective": [{"metric": "rms_e_steady", "joints": "sum"}],
                        "constraint": [{"metric": "max_abs_tau", "joints": "max", "max": [250.0, 350.0]}]}]}
    tune = parse_tune(data)
    assert [s.label for s in tune.searches] == ["nsga2/seed=1", "nsga2/seed=2", "budget/seed=7/max(max_abs_tau)<=250",
                                                "budget/seed=7/max(max_abs_tau)<=350"]
    budget = tune.searches[2]
    assert (budget.sampler, budget.trials, [o.label for o in budget.objectives]) == ("tpe", 5, ["sum(rms_e_steady)"])
    assert [c.max for c in budget.constraints] == [250.0]
    assert [len(f) for f in tune.fronts()] == [2]  # the budget search's single objective makes no other front
    assert [s.label for s in parse_tune(data, seed=9).searches] == [  # --seed replaces every seed
        "nsga2/seed=9", "budget/seed=9/max(max_abs_tau)<=250", "budget/seed=9/max(max_abs_tau)<=350"]


def test_a_trials_objectives_are_the_mean_or_the_max_over_its_scenarios():
    data = {"controllers": ["pid1"], "trials": 1, "train": {"scenarios": ["sine", "triangle"], "stop_time": 2.5},
            "space": {"pid1": {"controller.K_p[1]": {"factor": [0.1, 10]}}}}
    rows = [{"rms_e_steady[1]": 1.0, "rms_e_steady[2]": 2.0, "max_abs_tau[1]": 10.0, "max_abs_tau[2]": 30.0},
            {"rms_e_steady[1]": 3.0, "rms_e_steady[2]": 0.5, "max_abs_tau[1]": 50.0, "max_abs_tau[2]": 20.0}]
    mean = parse_tune(data).trial_values(rows)
    assert mean == {"sum(rms_e_steady)": (3.0 + 3.5) / 2, "max(max_abs_tau)": (30.0 + 50.0) / 2}
    data["train"]["over_scenarios"] = "max"
    assert parse_tune(data).trial_values(rows) == {"sum(rms_e_steady)": 3.5, "max(max_abs_tau)": 50.0}
    rows[1]["rms_e_steady[2]"] = None  # a metric that is not defined: no objective
    assert parse_tune(data).trial_values(rows)["sum(rms_e_steady)"] is None


@pytest.mark.parametrize("body, message", [
    (HEAD.replace('"tde_smc"', '"tde_smx"') + SPACE,
     "controllers: 'tde_smx' is not allowed: choose from pid_fontsm, pid_nftsm, pid1, pid2, tde_smc"),
    (HEAD + SPACE.replace("[0.1, 10]", "[-0.1, 10]"),
     "[space.pid1] controller.K_p[1]: factor = [-0.1, 10] is not allowed: a log-uniform range needs numbers > 0"),
    (HEAD + SPACE + '[space.pid_nftsm]\n"controller.c_bar_2[1]" = { uniform = [1.0, 1.9] }\n',
     "[space.pid_nftsm]: is not allowed: 'pid_nftsm' is not in controllers (pid1, tde_smc)"),
    (HEAD.replace('"pid1", ', '"pid_nftsm", ') + SPACE.replace("[space.pid1]", "[space.pid_nftsm]").replace(
        '"controller.K_p[1]" = { factor = [0.1, 10] }', '"controller.c_bar_2[1]" = { uniform = [1.0, 1.9] }'),
     "[space.pid_nftsm] controller.c_bar_2[1]: uniform = [1.0, 1.9] is not allowed: its lower bound 1.0 is outside "
     "the parameter's range (controller parameter c_bar_2[1] = 1.0 is not allowed: must be finite and in the open "
     "interval (1, 2))"),
    (HEAD.replace('"pid1", ', '"pid_nftsm", ') + SPACE.replace("[space.pid1]", "[space.pid_nftsm]").replace(
        '"controller.K_p[1]" = { factor = [0.1, 10] }', '"controller.c_bar_2[1]" = { factor = [0.9, 2.0] }'),
     "[space.pid_nftsm] controller.c_bar_2[1]: factor = [0.9, 2.0] is not allowed: its upper bound 2.5 is outside "
     "the parameter's range"),
    (HEAD + SPACE + '[[objective]]\nmetric = "rms_e_stedy"\njoints = "sum"\n',
     "[[objective]][0] metric: 'rms_e_stedy' is not allowed: did you mean rms_e_steady?"),
    (HEAD + SPACE + '[[objective]]\nmetric = "k_hat_max"\njoints = "max"\n',
     "[[objective]][0] metric: 'k_hat_max' is not allowed: it is not defined for pid1, tde_smc"),
    ('sampler = "cmaes"\n' + HEAD + SPACE, "sampler: 'cmaes' is not allowed: choose one of nsga2, tpe, random"),
    (HEAD.replace("stop_time = 2.5", "stop_time = 1.5") + SPACE,
     "[[objective]][0] metric: 'rms_e_steady' is not allowed: a steady-phase metric (t > 2 s) needs [train] "
     "stop_time > 2 s (it is 1.5 s)"),
    (HEAD + SPACE.replace('"controller.K_p[1]"', '"controller.K_q[1]"'),
     "[space.pid1] controller.K_q[1]: controller has no parameter named 'K_q[1]' (controller pid1); did you mean "
     "K_p[1]?"),
    (HEAD + SPACE.replace('"controller.K_p[1]"', '"plant.m2"'),
     "[space.pid1] plant.m2: the name must be controller.VARIABLE"),
    (HEAD + SPACE.split("[space.tde_smc]")[0], "[space.tde_smc]: is missing"),
    (HEAD + SPACE + "[[constraint]]\nmetric = \"max_abs_tau\"\njoints = \"max\"\nmax = [250, 350]\n",
     "[[constraint]][0] max: [250, 350] is not allowed: must be a finite number"),
    (HEAD + SPACE + '[[search]]\nname = "nsga2"\n', "[[search]][0] name: 'nsga2' is not allowed: another search"),
    (HEAD + SPACE + '[validate]\nscenarios = ["square"]\n', "[validate] scenarios: 'square' is not allowed"),
    (HEAD.replace('"pid1", ', "") + SPACE.split("[space.tde_smc]")[1].join(["[space.tde_smc]", ""])
     + '[validate]\nscenarios = ["triangle"]\n[validate.monte_carlo]\nsamples = 2\n'
       '"controller.K[1]" = { uniform = [0.9, 1.1], relative = true }\n',
     "[space.tde_smc] controller.K[1]: is also in [validate.monte_carlo]"),
    (HEAD + '[train.fixed]\n"plant.m2" = -1.0\n' + SPACE,
     "[train.fixed] plant.m2: pid1 sine: plant parameter m2 = -1.0 is not allowed"),
    (HEAD + SPACE + '[report.budgets]\n"max(rms_tau)" = [100.0]\n',
     "[report.budgets] max(rms_tau): is not allowed: budgets are given for the second objective of a front "
     "(max(max_abs_tau))"),
    (HEAD.replace("trials = 3", "trials = 0") + SPACE, "trials: 0 is not allowed: must be an integer >= 1"),
    (HEAD + SPACE + "population_size = 1\n", "[space.tde_smc] population_size: "),
    ('population_size = 1\n' + HEAD + SPACE, "population_size: 1 is not allowed: must be an integer >= 2"),
    (HEAD + SPACE + "[train\n", "not valid TOML"),
])
def test_bad_tuning_files_fail_in_one_line_with_exit_2(tmp_path, capsys, body, message):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    assert main(["tune", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: tuning file bad.toml: {message}") and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()  # nothing was run or written
