"""``failed`` rows of a study produced for real on the study's own LocalCluster
(master.studies.engine.open_client): a run whose plant FMU refuses its parameters, a broken FMU file, and a run
whose worker process is killed (SIGKILL) each time it starts it, twice. Each must be one failed row with a message
that says why, and the other runs must not suffer.
The study's relative controller gain is checked in the parameters each run's FMU received."""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import shutil
from pathlib import Path

import pytest

from master.results.csv_file import read_csv
from master.results.files import versions
from master.studies.engine import execute, open_client
from master.studies.spec import parse_study
from master.studies.study import run_study

pytestmark = pytest.mark.fmu
KP_LAW = {"pid_fontsm": 60.0, "pid1": 1500.0}  # K_p[1] of Table 1


@pytest.fixture(scope="module")
def client():
    with open_client(workers=2, dashboard=False) as (c, info):
        assert info["workers"] == 2
        yield c


def killer_plugin(prefix: str, log: Path):
    """A worker plugin that SIGKILLs its own worker process when a task whose key starts with ``prefix`` starts
    executing there, after noting the process id in ``log``. Defined here so that cloudpickle ships it by value."""
    import signal

    from distributed import WorkerPlugin

    class KillOnStart(WorkerPlugin):
        def transition(self, key, start, finish, **kwargs):
            if finish == "executing" and str(key).startswith(prefix):
                with open(log, "a") as f:
                    f.write(f"{os.getpid()}\n")
                os.kill(os.getpid(), signal.SIGKILL)

    return KillOnStart()


def small_study(fmu_dir: Path):
    return parse_study({
        "fmu_dir": str(fmu_dir), "controllers": ["pid_fontsm", "pid1"], "scenarios": ["sine"], "stop_time": 0.3,
        "save_series": True,
        "monte_carlo": {"samples": 3, "seed": 11,
                        "controller": {"K_p[1]": {"uniform": [0.5, 1.5], "relative": True}}},
    }, "failures.toml")


def past_the_checks(planned, **plant):
    """``planned`` with plant parameter values the master would refuse, as a foreign host could set them: the
    plant FMU must refuse them itself."""
    params = copy.copy(planned.spec.plant)
    for name, value in plant.items():
        object.__setattr__(params, name, value)
    spec = copy.copy(planned.spec)
    object.__setattr__(spec, "plant", params)
    return dataclasses.replace(planned, spec=spec)


@pytest.fixture(scope="module")
def failing_study(client, fmu_dir, tmp_path_factory):
    study = small_study(fmu_dir)
    planned = study.runs()
    assert [p.spec.controller for p in planned] == ["pid_fontsm"] * 3 + ["pid1"] * 3
    planned[1] = past_the_checks(planned[1], m2=-1.0)
    unrunnable, doomed = planned[1], planned[4]
    out = tmp_path_factory.mktemp("failures")
    deaths = out / "deaths.txt"
    client.register_plugin(killer_plugin(f"run-{doomed.run_id}-", deaths), name="kill-doomed")
    try:
        df = run_study(study, client=client, out=out)
    finally:
        client.unregister_worker_plugin("kill-doomed")
    return study, df, out, unrunnable.run_id, doomed.run_id, deaths


def test_a_run_whose_fmu_refuses_its_parameters_is_a_failed_row_saying_why(failing_study):
    _, df, _, unrunnable, _, _ = failing_study
    row = df[df["run_id"] == unrunnable].iloc[0]
    assert row["status"] == "failed"
    assert "plant parameter m2 = -1.0 is not allowed" in row["message"] and "\n" not in row["message"], \
        row["message"]
    assert math.isnan(row["rms_e[1]"]) and math.isnan(row["max_abs_tau[2]"])


def test_a_run_whose_worker_dies_twice_is_a_failed_row_and_the_others_finish(failing_study):
    study, df, out, unrunnable, doomed, deaths = failing_study
    pids = deaths.read_text().split()
    assert len(pids) == 2 and len(set(pids)) == 2  # two worker processes died running it
    row = df[df["run_id"] == doomed].iloc[0]
    assert row["status"] == "failed"
    assert row["message"].startswith("the task failed (its worker died twice): "), row["message"]
    assert "2 different workers" in row["message"]
    others = df[~df["run_id"].isin([doomed, unrunnable])]
    assert len(others) == 4 and (others["status"] == "ok").all(), others[["run_id", "status", "message"]]
    assert set(df["run_id"]) == {p.run_id for p in study.runs()} and len(df) == 6
    # the rows on disk are those returned, and SUMMARY.md counts the failures: 1 of 3 runs per controller
    on_disk = read_csv(out / "runs.csv")
    assert list(on_disk["status"]) == list(df["status"]) and (on_disk["status"] == "failed").sum() == 2
    summary = (out / "SUMMARY.md").read_text()
    assert "| pid_fontsm | sine | 3 | 33.3 % | 0.0 % |" in summary
    assert "| pid1 | sine | 3 | 33.3 % | 0.0 % |" in summary


def test_the_fmus_get_the_relative_gain(failing_study):
    study, df, out, unrunnable, doomed, _ = failing_study
    for _, row in df[df["status"] == "ok"].iterrows():
        planned = next(p for p in study.runs() if p.run_id == row["run_id"])
        (sidecar,) = (out / "series" / row["run_id"]).glob("*.json")
        given = json.loads(sidecar.read_text())["parameters"]["controller"]["K_p[1]"]
        assert given == row["controller.K_p[1]"] == planned.spec.overrides["controller.K_p[1]"]
        factor = given / KP_LAW[row["controller"]]
        assert 0.5 <= factor <= 1.5 and not 0.5 <= given <= 1.5  # a factor on the default, applied


def test_study_json_records_versions_and_timing(failing_study):
    _, df, out, _, _, _ = failing_study
    meta = json.loads((out / "study.json").read_text())
    assert meta["status"] == "finished" and meta["runs"] == meta["runs_submitted"] == 6
    assert meta["versions"] == versions() and {"python", "cable-cosim", "fmpy", "numpy"} <= set(meta["versions"])
    assert all(isinstance(v, str) and v for v in meta["versions"].values())
    timing = meta["timing"]
    assert set(timing) == {"wall_s", "runs_done", "runs_per_minute", "loop_s_sum"}
    assert timing["runs_done"] == 6 and timing["wall_s"] > 0 and timing["runs_per_minute"] > 0
    # the coupling loops of the 4 ok runs, each shorter than its run's wall time
    ok = df[df["status"] == "ok"]
    assert 0 < timing["loop_s_sum"] < ok["wall_s"].sum()


def test_a_broken_fmu_file_fails_every_run_with_its_reason(client, fmu_dir, tmp_path):
    broken = tmp_path / "fmus"
    broken.mkdir()
    shutil.copy(fmu_dir / "PidFontsm.fmu", broken)
    (broken / "CablePlant.fmu").write_bytes((fmu_dir / "CablePlant.fmu").read_bytes()[:100_000])  # cut short
    specs = [p for p in small_study(fmu_dir).runs() if p.spec.controller == "pid_fontsm"]
    rows = []
    execute(specs, client, broken, False, lambda spec, outcome: rows.append(outcome["row"]))
    assert sorted(r["run_id"] for r in rows) == sorted(p.run_id for p in specs)
    for r in rows:
        assert r["status"] == "failed"
        assert r["message"] == "BadZipFile: File is not a zip file", r["message"]
    # the cluster is sound afterwards: the good FMUs run
    rows.clear()
    execute(specs[:1], client, fmu_dir, False, lambda spec, outcome: rows.append(outcome["row"]))
    assert rows[0]["status"] == "ok"
