"""`cable-cosim tune` for real: studies/tune_small.toml (two laws, a few trials) on a local cluster and on a
`dask scheduler` with two `dask worker` processes; SIGKILL and SIGINT, then --resume; one worker, same trials;
the front, hypervolume and reproduction lines of the report recomputed from trials.csv; a diverging trial."""
from __future__ import annotations

import json
import math
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from master.cli.main import main
from master.results.csv_file import read_csv
from master.results.metrics import METRIC_NAMES, run_metrics
from master.studies.tune import run_tune
from tests.integration.dask_cluster import dask_cluster
from tests.integration.dask_cluster import env as _env

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
SMALL = (ROOT / "studies" / "tune_small.toml").read_text()
ACC, EFFORT = "sum(rms_e_steady)", "max(max_abs_tau)"
KEY = ["controller", "search", "trial"]
TDE = [f"controller.{n}[{i}]" for n in ("lambda_1", "K", "phi", "M_bar") for i in (1, 2)]
PID = [f"controller.{n}[{i}]" for n in ("K_p", "K_i", "K_d") for i in (1, 2)]


def _lines(df: pd.DataFrame) -> pd.DataFrame:
    """trials.csv without wall times, in (controller, search, trial) order."""
    return df.drop(columns=["wall_s"]).sort_values(KEY).reset_index(drop=True)


@pytest.fixture(scope="module")
def files(tmp_path_factory, fmu_dir):
    """tune_small.toml with the session's FMUs, and the same with 5 trials and without [validate] (the faster
    tests of one worker and of resume: its 5th trial is NSGA-II's first child of a population of 4)."""
    d = tmp_path_factory.mktemp("tune")
    small, quick = d / "small.toml", d / "quick.toml"
    small.write_text(f'fmu_dir = "{fmu_dir}"\n' + SMALL)
    assert "trials = 8\n" in SMALL
    quick.write_text(f'fmu_dir = "{fmu_dir}"\n' + SMALL.split("[validate]")[0].replace("trials = 8\n", "trials = 5\n"))
    return small, quick


@pytest.fixture(scope="module")
def local(files, client, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    return out, run_tune(files[0], client=client, out=out)


@pytest.fixture(scope="module")
def serial(files, tmp_path_factory):
    """The quick file on one worker, through the command line."""
    out = tmp_path_factory.mktemp("serial")
    r = subprocess.run([sys.executable, "-m", "master.cli", "tune", str(files[1]), "--out", str(out), "--workers", "1"],
                       env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return out


def test_a_tune_of_two_laws_on_a_local_cluster(local):
    out, df = local
    assert list(df.columns) == ["controller", "search", "trial", *TDE, *PID, "status", "message", "feasible", ACC,
                                EFFORT, *(f"sine:{m}" for m in METRIC_NAMES), "wall_s"]
    for c in ("tde_smc", "pid1"):
        mine = df[df["controller"] == c]
        assert sorted(mine[mine["search"] == "nsga2/seed=1"]["trial"]) == list(range(8))  # the budget, once each
        (t1,) = mine[mine["search"] == "table1"].itertuples()
        assert t1.status == "ok" and t1.feasible  # Table 1's gains, evaluated once
    assert df[df["search"] == "table1"].set_index("controller").loc["pid1", "controller.K_p[1]"] == 1500.0
    assert set(df["status"]) <= {"ok", "diverged", "failed"}
    ok = df["status"] == "ok"
    assert (df.loc[~ok, "feasible"] == False).all()  # noqa: E712  a trial that did not run ok is infeasible
    assert ((df[EFFORT] <= 2000.0) | ~df["feasible"]).all() and (df.loc[df[EFFORT] > 2000.0, "feasible"] == 0).all()
    meta = json.loads((out / "tune.json").read_text())
    assert meta["status"] == "finished" and meta["versions"]["optuna"] and meta["versions"]["cable-cosim"]
    assert meta["budget"]["trials_total"] == 16 and meta["seeds"] == [1] and meta["timing"]["trials_done"] == 18
    assert meta["searches"][0]["sampler"] == "nsga2" and "[space.tde_smc]" in meta["tune"]
    for name in ("REPORT.md", "pareto.csv", "validation.csv", "fronts.png", "hypervolume.png", "validation.png"):
        assert (out / name).stat().st_size > 200, name


def _brute_front(df: pd.DataFrame, controller: str) -> set[int]:
    sub = df[(df["controller"] == controller) & (df["search"] != "table1") & df["feasible"].astype(bool)]
    pts = [(t, a, e) for t, a, e in zip(sub["trial"], sub[ACC], sub[EFFORT]) if np.isfinite([a, e]).all()]
    return {t for t, a, e in pts if not any(a2 <= a and e2 <= e and (a2 < a or e2 < e) for _, a2, e2 in pts)}


def test_pareto_csv_is_the_brute_force_front_of_trials_csv(local):
    out, df = local
    pareto = read_csv(out / "pareto.csv")
    assert list(pareto.columns) == list(df.columns)
    for c in ("tde_smc", "pid1"):
        mine = pareto[pareto["controller"] == c]
        assert set(mine["trial"]) == _brute_front(df, c) and len(mine) == len(set(mine["trial"])) > 0
    merged = pareto.merge(df, on=KEY, suffixes=("", "_trials"))
    for col in (ACC, EFFORT, *TDE, "sine:rms_e_steady[1]"):
        assert ((merged[col] == merged[f"{col}_trials"]) | merged[col].isna()).all(), col  # the lines of trials.csv


def _union_area(boxes: list[tuple[float, float]]) -> float:
    """The area of the union of the boxes [x, 1] x [y, 1], on the grid of their corners (another algorithm than
    the sweep of master.studies.pareto)."""
    xs, ys = sorted({x for x, _ in boxes} | {1.0}), sorted({y for _, y in boxes} | {1.0})
    area = 0.0
    for x0, x1 in zip(xs, xs[1:]):
        for y0, y1 in zip(ys, ys[1:]):
            if any(x <= x0 and y <= y0 for x, y in boxes):
                area += (x1 - x0) * (y1 - y0)
    return area


def test_the_reported_hypervolumes_are_an_independent_recomputation(local):
    out, df = local
    fronts = {c: df[(df["controller"] == c) & df["trial"].isin(_brute_front(df, c)) & (df["search"] != "table1")]
              for c in ("tde_smc", "pid1")}
    union = pd.concat(fronts.values())
    ideal = [union[ACC].min(), union[EFFORT].min()]
    ref = [1.1 * union[ACC].max(), 2000.0]  # the accuracy has no constraint; the torque's is 2000 N.m

    def z(v: float, k: int) -> float:
        return (math.log10(v) - math.log10(ideal[k])) / (math.log10(ref[k]) - math.log10(ideal[k]))

    (summary,) = json.loads((out / "tune.json").read_text())["fronts"]
    assert summary["ideal"] == pytest.approx(ideal, rel=1e-12) and summary["reference"] == pytest.approx(ref)
    report = (out / "REPORT.md").read_text()
    for c, f in fronts.items():
        expected = _union_area([(z(a, 0), z(e, 1)) for a, e in zip(f[ACC], f[EFFORT])])
        assert summary["laws"][c]["hypervolume"] == pytest.approx(expected, rel=1e-9), c
        assert f"{c} {expected:.4g}" in report  # the hypervolume ranking's line


def test_validation_covers_the_front_and_table_1_on_every_scenario_and_plant(local):
    out, df = local
    validation = read_csv(out / "validation.csv")
    assert set(validation["scenario"]) == {"triangle"} and set(validation["plant"]) == {"nominal", "mc"}
    pareto = read_csv(out / "pareto.csv")
    for c in ("tde_smc", "pid1"):
        top = pareto[pareto["controller"] == c].sort_values(ACC).head(3)  # [validate] top = 3
        for row in [*top.itertuples(), *df[(df["controller"] == c) & (df["search"] == "table1")].itertuples()]:
            v = validation[(validation["controller"] == c) & (validation["search"] == row.search)
                           & (validation["trial"] == row.trial)]
            assert sorted(v["plant"]) == ["mc", "mc", "nominal"], (c, row.search, row.trial)  # 2 Monte Carlo plants
            nominal = v[v["plant"] == "nominal"].iloc[0]
            assert nominal[ACC] == nominal["rms_e_steady[1]"] + nominal["rms_e_steady[2]"]
    assert "| tde_smc | triangle nominal |" in (out / "REPORT.md").read_text()


def _declared(fmu: Path) -> dict[str, str | None]:
    from fmpy import read_model_description

    md = read_model_description(str(fmu), validate=False)
    return {v.name: v.unit or (v.declaredType.unit if v.declaredType is not None else None)
            for v in md.modelVariables}


def test_every_table_of_a_tune_has_the_units_of_its_columns_from_the_fmus(local, fmu_dir):
    out, df = local
    plant, tde, pid = (_declared(Path(fmu_dir) / f"{n}.fmu") for n in ("CablePlant", "TdeSmc", "Pid"))
    for table in ("trials.csv", "pareto.csv", "validation.csv"):
        body = json.loads((out / table.replace(".csv", ".units.json")).read_text())
        units = body["units"]
        assert body["table"] == table and list(units) == list(read_csv(out / table).columns), table
        assert units[ACC] == plant["q[1]"] == "rad" and units[EFFORT] == tde["tau[1]"] == "N.m"
        assert units["controller"] is None and units["status"] is None and units["wall_s"] == "s"
    trials = json.loads((out / "trials.units.json").read_text())["units"]
    assert trials["controller.M_bar[1]"] == tde["M_bar[1]"]  # a parameter of one law
    assert trials["controller.K_p[1]"] == pid["K_p[1]"] == "N.m/rad"
    assert trials["sine:rms_e_steady[2]"] == "rad" and trials["sine:max_abs_tau[1]"] == "N.m"
    validation = json.loads((out / "validation.units.json").read_text())["units"]
    varied = [c for c in validation if c.startswith("plant.")]
    assert varied and all(validation[c] == plant[c.removeprefix("plant.")] for c in varied)


def test_rerunning_a_trial_with_its_set_lines_gives_its_training_metrics_bit_for_bit(local, fmu_dir, tmp_path):
    out, df = local
    report = (out / "REPORT.md").read_text()
    lines = [line for line in report.splitlines() if line.startswith("cable-cosim run --controller")]
    assert len(lines) == 2  # the most accurate feasible trial of each law
    for k, line in enumerate(lines):
        args = shlex.split(line)[2:]
        target = tmp_path / str(k)
        subprocess.run([sys.executable, "-m", "master.cli", "run", *args, "--fmu-dir", str(fmu_dir), "--out",
                        str(target), "--no-plot", "--progress", "off"], env=_env(), check=True, capture_output=True)
        (csv_path,) = target.glob("*.csv")
        meta = json.loads(csv_path.with_suffix(".json").read_text())
        c = args[args.index("--controller") + 1]
        sets = dict(a.split("=", 1) for a in args if "=" in a)
        mine = df[(df["controller"] == c) & (df["search"] != "table1") & df["feasible"].astype(bool)]
        best = mine.sort_values([ACC, EFFORT]).iloc[0]
        assert {name: float(text) for name, text in sets.items()} == {n: best[n] for n in (TDE if c == "tde_smc"
                                                                                            else PID)}
        recomputed = run_metrics(read_csv(csv_path), meta["parameters"]["controller"])
        for j, m in recomputed.items():
            for name, value in m.items():
                got = best[f"sine:{name}[{j}]"]
                assert (math.isnan(got) if value is None else got == value), (c, name, j, got, value)
        for name, value in meta["metrics"].items():  # the sidecar sums its streamed blocks: the last bit may differ
            got = best[f"sine:{name}"]
            assert (math.isnan(got) if value is None else got == pytest.approx(value, rel=1e-14, abs=0)), name


def test_a_diverging_trial_is_recorded_infeasible_and_is_not_on_the_front(serial):
    # the space lets M_bar reach 10 x Table 1's: with seed 1, some TDE-SMC trials diverge
    df = read_csv(serial / "trials.csv")
    diverged = df[df["status"] == "diverged"]
    assert len(diverged) >= 1 and set(diverged["controller"]) == {"tde_smc"}
    assert not diverged["feasible"].astype(bool).any() and diverged["message"].str.contains("diverged").all()
    pareto = read_csv(serial / "pareto.csv")
    assert not set(zip(diverged["controller"], diverged["trial"])) & set(zip(pareto["controller"], pareto["trial"]))


def test_optuna_is_told_each_trial_as_trials_csv_records_it(serial):
    """The journal against trials.csv: an ok trial is COMPLETE with its objectives and its constraint's margin
    (max |tau| - 2000 N.m); a diverged one COMPLETE and infeasible (+inf objectives and constraints), so that
    the sampler learns from it; the Table 1 points are not Optuna trials."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    storage = JournalStorage(JournalFileBackend(str(serial / "optuna.journal")))
    df = read_csv(serial / "trials.csv").set_index(KEY)
    seen = 0
    for summary in optuna.get_all_study_summaries(storage):
        controller, search = summary.study_name.split("|")
        for t in optuna.load_study(study_name=summary.study_name, storage=storage).trials:
            line = df.loc[(controller, search, t.number)]
            assert t.state == optuna.trial.TrialState.COMPLETE, (controller, t.number, line["status"])
            if line["status"] == "ok":
                assert t.values == [line[ACC], line[EFFORT]]
                assert t.constraints == {"max(max_abs_tau)<=2000": line[EFFORT] - 2000.0}
            else:
                assert line["status"] == "diverged"
                assert t.values == [math.inf, math.inf]
                assert t.constraints == {"diverged": math.inf, "max(max_abs_tau)<=2000": math.inf}
            seen += 1
    assert seen == int((df.index.get_level_values("search") != "table1").sum()) and \
        (df["status"] == "diverged").sum() >= 1


REFUSING = """controllers = ["pid_fontsm"]
trials = 3
sampler = "random"
seed = 1
[train]
scenarios = ["sine"]
stop_time = 2.1
[space.pid_fontsm]
"controller.k_1_min[1]" = { factor = [0.1, 10] }
"controller.k_1_max[1]" = { factor = [0.1, 10] }
"""


def test_a_refused_trial_is_recorded_not_counted_and_told_as_infeasible(fmu_dir, client, tmp_path):
    """Draws with k_1_min[1] >= k_1_max[1], which the law refuses: a line of trials.csv each, no run, not
    counted against the budget of 3, and told to Optuna as a complete, infeasible trial."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    path = tmp_path / "refusing.toml"
    path.write_text(f'fmu_dir = "{fmu_dir}"\n' + REFUSING)
    df = run_tune(path, client=client, out=tmp_path / "out")
    trials = df[df["search"] != "table1"]
    refused = trials[trials["status"] == "refused"]
    assert len(refused) >= 1 and (refused["controller.k_1_min[1]"] >= refused["controller.k_1_max[1]"]).all()
    assert (refused["wall_s"] == 0).all() and not refused["feasible"].astype(bool).any()
    assert len(trials) - len(refused) == 3
    study = optuna.load_study(study_name="pid_fontsm|random/seed=1",
                              storage=JournalStorage(JournalFileBackend(str(tmp_path / "out" / "optuna.journal"))))
    by_number = {t.number: t for t in study.trials}
    assert sorted(by_number) == sorted(trials["trial"])
    for n in refused["trial"]:
        t = by_number[n]
        assert t.state == optuna.trial.TrialState.COMPLETE and t.values == [math.inf, math.inf]
        assert t.constraints == {"refused": math.inf}


def test_the_same_seed_on_one_worker_gives_the_same_trials(serial, files, tmp_path):
    r = subprocess.run([sys.executable, "-m", "master.cli", "tune", str(files[1]), "--out", str(tmp_path / "again"),
                        "--workers", "1"], env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(_lines(read_csv(tmp_path / "again" / "trials.csv")),
                                  _lines(read_csv(serial / "trials.csv")))


def _interrupt(cmd: list[str], trials: Path, lines: int, sig: signal.Signals) -> int:
    """Start ``cmd``, send ``sig`` to its process group (the tune and its local workers) once trials.csv holds
    ``lines`` trials and the next one is running; return its exit status."""
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        if trials.exists() and trials.read_text().count("\n") >= lines + 1:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the tune ended before it could be interrupted"
    time.sleep(0.05)  # into the next trial's run (a kill while a trial is drawn is the test below)
    os.killpg(proc.pid, sig)
    return proc.wait(timeout=60)


def test_sigkill_then_ctrl_c_then_resume_gives_the_trials_of_an_uninterrupted_tune(serial, files, tmp_path):
    out = tmp_path / "killed"
    trials = out / "trials.csv"
    cmd = [sys.executable, "-m", "master.cli", "tune", str(files[1]), "--out", str(out), "--workers", "1"]
    assert _interrupt(cmd, trials, 4, signal.SIGKILL) == -signal.SIGKILL
    killed = trials.read_text()
    with open(trials, "a") as f:  # a line cut short by the kill
        f.write("tde_smc,nsga2/seed=1,3,0.5")
    assert _interrupt(cmd + ["--resume"], trials, 8, signal.SIGINT) == 130
    interrupted = trials.read_text()
    assert interrupted.startswith(killed) and json.loads((out / "tune.json").read_text())["status"] == "interrupted"
    r = subprocess.run(cmd + ["--resume"], env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert trials.read_text().startswith(interrupted)  # the lines written before are kept as they were
    df = read_csv(trials)
    assert not df.duplicated(KEY).any() and len(df) == 12  # no trial lost, none twice
    pd.testing.assert_frame_equal(_lines(df), _lines(read_csv(serial / "trials.csv")))


def test_a_trial_asked_but_not_told_is_told_from_its_line_or_recorded_as_interrupted(serial, files, client,
                                                                                     tmp_path):
    import shutil

    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    out = tmp_path / "crashed"
    shutil.copytree(serial, out)
    journal = out / "optuna.journal"
    logs = journal.read_text().splitlines(keepends=True)
    last_tell = max(k for k, line in enumerate(logs) if json.loads(line)["op_code"] == 6)
    journal.write_text("".join(logs[:last_tell] + logs[last_tell + 1:]))  # written to trials.csv, never told
    before = (out / "trials.csv").read_text()
    run_tune(files[1], client=client, out=out, resume=True)
    assert (out / "trials.csv").read_text() == before  # told from its line: nothing evaluated again
    storage = JournalStorage(JournalFileBackend(str(journal)))
    for name in ("tde_smc|nsga2/seed=1", "pid1|nsga2/seed=1"):
        states = [t.state for t in optuna.load_study(study_name=name, storage=storage).trials]
        assert len(states) == 5 and optuna.trial.TrialState.RUNNING not in states

    # a trial killed while its parameters were drawn: recorded, told FAIL, not counted against the budget
    study = optuna.load_study(study_name="pid1|nsga2/seed=1", storage=storage)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study.ask({"controller.K_p[1]": optuna.distributions.FloatDistribution(150.0, 15000.0, log=True)})
    more = files[1].read_text().replace("trials = 5", "trials = 6")  # a larger budget on resume
    (tmp_path / "more.toml").write_text(more)
    run_tune(tmp_path / "more.toml", client=client, out=out, resume=True)
    df = read_csv(out / "trials.csv")
    pid = df[(df["controller"] == "pid1") & (df["search"] == "nsga2/seed=1")]
    assert pid.set_index("trial").loc[5, "status"] == "interrupted" and not pid.set_index("trial").loc[5, "feasible"]
    assert sorted(pid[pid["status"] != "interrupted"]["trial"]) == [*range(5), 6]  # 6 counted trials
    assert len(df[(df["controller"] == "tde_smc") & (df["search"] == "nsga2/seed=1")]) == 6


def test_without_resume_an_existing_tune_is_kept(local, files, capsys):
    out = local[0]
    before = (out / "trials.csv").read_bytes()
    assert main(["tune", str(files[0]), "--out", str(out)]) == 2
    assert "already holds a tune: pass --resume" in capsys.readouterr().err
    assert (out / "trials.csv").read_bytes() == before


def test_resume_refuses_another_tuning_file(local, files, tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text(files[0].read_text().replace('"controller.K_p[1]" = { factor = [0.1, 10] }',
                                                  '"controller.K_p[1]" = { factor = [0.5, 2] }'))
    before = (local[0] / "trials.csv").read_bytes()
    assert main(["tune", str(other), "--out", str(local[0]), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "holds a tune of another file (spaces differ)" in err and err.count("\n") == 1
    assert (local[0] / "trials.csv").read_bytes() == before


def test_without_out_the_trials_stay_in_memory(files, client, tmp_path):
    one = tmp_path / "one.toml"
    one.write_text(files[1].read_text().replace('controllers = ["tde_smc", "pid1"]', 'controllers = ["pid1"]')
                   .replace("trials = 5", "trials = 2").split("[space.tde_smc]")[0]
                   + "[space.pid1]\n" + files[1].read_text().split("[space.pid1]\n")[1])
    df = run_tune(one, client=client)
    assert sorted(zip(df["search"], df["trial"])) == [("nsga2/seed=1", 0), ("nsga2/seed=1", 1), ("table1", 0)]
    assert not list(tmp_path.glob("*.csv")) and df["feasible"].all()


def test_the_tune_on_a_dask_scheduler_and_two_workers(files, tmp_path):
    with dask_cluster(tmp_path / "workers") as (address, workers):
        out = tmp_path / "cluster"
        r = subprocess.run([sys.executable, "-m", "master.cli", "tune", str(files[1]), "--out", str(out),
                            "--scheduler", address], env=_env(), capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        df = read_csv(out / "trials.csv")
        assert len(df) == 12 and not df.duplicated(KEY).any() and set(df["status"]) <= {"ok", "diverged", "failed"}
        meta = json.loads((out / "tune.json").read_text())
        assert meta["cluster"]["scheduler"] == address and meta["cluster"]["workers"] == 2
        pareto = read_csv(out / "pareto.csv")
        for c in ("tde_smc", "pid1"):
            assert set(pareto[pareto["controller"] == c]["trial"]) == _brute_front(df, c)
        for p in workers:
            p.send_signal(signal.SIGTERM)
        assert [p.wait(timeout=30) for p in workers] == [0, 0]
