"""`cable-cosim study` on Dask: a local cluster, a real `dask scheduler` + `dask worker` cluster,
kill and resume, validation errors, bit-identity with `cable-cosim run`, failing runs as rows."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from master.cli.main import main
from master.results.csv_file import read_csv
from master.results.metrics import METRIC_NAMES, metrics_of, run_metrics
from master.studies.spec import load_study
from master.studies.study import run_study
from tests.integration.dask_cluster import dask_cluster
from tests.integration.dask_cluster import env as _env

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]

SMALL = """
controllers = ["pid_fontsm", "pid1"]
scenarios = ["sine"]
stop_time = 0.5
step = 1e-3

[grid]
tde_delay_steps = [1, 3]

[monte_carlo]
samples = 3
seed = 7
plant.m2 = { uniform = [0.8, 1.2], relative = true }
"plant.F_c[1]" = { normal = [5.0, 1.0] }
"""


def _rows(path: Path) -> set[tuple]:
    """runs.csv as a set of rows without wall_s (NaN written as the empty string)."""
    df = read_csv(path).drop(columns=["wall_s"])
    return {tuple("" if isinstance(v, float) and math.isnan(v) else v for v in r) for r in df.itertuples(index=False)}


@pytest.fixture(scope="module")
def small(tmp_path_factory, fmu_dir):
    d = tmp_path_factory.mktemp("small")
    path = d / "small.toml"
    path.write_text(f'fmu_dir = "{fmu_dir}"\n' + SMALL)
    return path


@pytest.fixture(scope="module")
def local_run(small, client, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    df = run_study(small, client=client, out=out)
    return out, df


def test_small_study_on_a_local_cluster(local_run, small):
    out, df = local_run
    study = load_study(small)
    assert len(df) == 12 == len(study.runs())
    assert set(df["run_id"]) == {p.run_id for p in study.runs()}
    assert (df["status"] == "ok").all()
    assert list(df.columns[:6]) == ["run_id", "controller", "scenario", "tde_delay_steps", "plant.m2", "plant.F_c[1]"]
    assert set(METRIC_NAMES) <= set(df.columns)
    # common random numbers: both controllers and both delays see the same three plants
    plants = df.groupby(["controller", "tde_delay_steps"])["plant.m2"].apply(lambda x: tuple(sorted(x)))
    assert len(set(plants)) == 1 and len(plants) == 4
    meta = json.loads((out / "study.json").read_text())
    assert meta["status"] == "finished" and meta["runs"] == 12 and "cluster" in meta
    assert meta["versions"]["cable-cosim"] == metadata.version("cable-cosim")
    units = json.loads((out / "runs.units.json").read_text())
    assert units["table"] == "runs.csv" and list(units["units"]) == list(df.columns)
    assert {k: units["units"][k] for k in ("run_id", "status", "wall_s", "tde_delay_steps", "plant.m2",
                                           "plant.F_c[1]", "rms_e_steady[1]", "max_abs_tau[2]")} \
        == {"run_id": None, "status": None, "wall_s": "s", "tde_delay_steps": "steps", "plant.m2": "kg",
            "plant.F_c[1]": "N.m", "rms_e_steady[1]": "rad", "max_abs_tau[2]": "N.m"}
    summary = (out / "SUMMARY.md").read_text()
    assert "| pid_fontsm | sine | 6 | 0.0 % | 0.0 % |" in summary and "Spearman" in summary


def test_the_same_study_on_a_dask_scheduler_and_two_workers(local_run, small, tmp_path):
    with dask_cluster(tmp_path / "workers") as (address, workers):
        out = tmp_path / "cluster"
        r = subprocess.run([sys.executable, "-m", "master.cli", "study", str(small), "--out", str(out),
                            "--scheduler", address], env=_env(), capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert _rows(out / "runs.csv") == _rows(local_run[0] / "runs.csv")
        # a worker that ran FMUs exits normally, with status 0
        for p in workers:
            p.send_signal(signal.SIGTERM)
        assert [p.wait(timeout=30) for p in workers] == [0, 0]


def test_sigkill_then_resume_gives_the_rows_of_an_uninterrupted_study(local_run, small, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "master.cli", "study", str(small), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    runs = out / "runs.csv"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        if runs.exists() and runs.read_text().count("\n") >= 4:  # header + 3 runs
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # the study and its local workers
    proc.wait()
    done = runs.read_text().count("\n") - 1
    assert 3 <= done < 12
    with open(runs, "a") as f:  # a line cut short by the kill
        f.write("0123456789abcdef,pid_fontsm,sine,1,1.05")
    r = subprocess.run(cmd + ["--resume"], env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"{done} already in runs.csv" in r.stderr
    df = read_csv(runs)
    assert len(df) == 12 and df["run_id"].is_unique
    assert _rows(runs) == _rows(local_run[0] / "runs.csv")


def test_without_resume_an_existing_runs_csv_is_kept(local_run, small, capsys):
    before = (local_run[0] / "runs.csv").read_bytes()
    assert main(["study", str(small), "--out", str(local_run[0])]) == 2
    assert "already holds runs: pass --resume" in capsys.readouterr().err
    assert (local_run[0] / "runs.csv").read_bytes() == before


@pytest.mark.parametrize("body, message", [
    ('[monte_carlo]\nsamples = 3\nplant.m2 = { uniform = [1.2, 0.8], relative = true }\n',
     "error: study file bad.toml: [monte_carlo] plant.m2: relative uniform = [1.2, 0.8] is not allowed: "
     "lo must be < hi"),
    ('[monte_carlo]\nsamples = 3\nplant.m2 = { normal = [1.0, 0.0] }\n',
     "error: study file bad.toml: [monte_carlo] plant.m2: normal = [1.0, 0.0] is not allowed: the second number "
     "(sd) must be > 0"),
    ('[monte_carlo]\nsamples = 0\nplant.m2 = { uniform = [0.8, 1.2] }\n',
     "error: study file bad.toml: [monte_carlo] samples: 0 is not allowed: must be an integer >= 1"),
    ('[monte_carlo]\nsamples = 2\ntde_delay_steps = { normal = [3, 1] }\n',
     "error: study file bad.toml: [monte_carlo] tde_delay_steps: normal = [3, 1] is not allowed: an integer "
     "parameter takes an absolute uniform = [lo, hi] of integers"),
    ('[grid]\nplant.mass = [1.0, 2.0]\n', "error: study file bad.toml: [grid] plant.mass: pid1 sine: "),
    ('[grid]\nplant.m2 = [1.0, -2.0]\n', "error: study file bad.toml: [grid] plant.m2: pid1 sine: plant parameter "
                                         "m2 = -2.0 is not allowed"),
    ('[fixed]\nmotor.m2 = 1.0\n', "error: study file bad.toml: [fixed] motor.m2: the name must be COMPONENT.VARIABLE"),
    ('tde_delay_steps = 0\n', "error: study file bad.toml: pid1 sine: tde-delay-steps = 0 is not allowed"),
    ('step = "long"\n', "error: study file bad.toml: step: 'long' is not allowed: must be a number"),
    ('[grid\n', "error: study file bad.toml: not valid TOML"),
    ('[grid]\ncontroller.K_p[1] = [20, 40]\n', "error: study file bad.toml: not valid TOML: Expected '=' after a key "
                                               "in a key/value pair (at line 5, column 15); a name with an index must "
                                               "be quoted: write \"controller.K_p[1]\" = ..."),
    ('output_interval = 0.01\n', "error: study file bad.toml: output_interval: is only allowed with save_series = "
                                 "true"),
    ('save_series = true\nvariables = ["plant.qq"]\n', "error: study file bad.toml: variables: plant.qq is not "
                                                       "allowed: it names no recorded column; did you mean plant.q?"),
    ('save_series = true\noutput_interval = 0.0015\n', "error: study file bad.toml: output_interval: 0.0015 is not "
                                                       "allowed: must be a whole multiple of the step h = 0.001 s"),
])
def test_validation_errors_are_one_line_and_exit_2(tmp_path, capsys, body, message):
    path = tmp_path / "bad.toml"
    head = 'controllers = ["pid1"]\nscenarios = ["sine"]\nstop_time = 0.5\n'
    path.write_text(head + body)
    assert main(["study", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()  # nothing was submitted or written


def test_a_rows_metrics_are_bit_identical_to_cable_cosim_run(local_run, fmu_dir, tmp_path):
    df = local_run[1]
    for _, row in df.iloc[[0, 5, 9]].iterrows():
        out = tmp_path / row.run_id
        cmd = [sys.executable, "-m", "master.cli", "run", "--controller", row.controller, "--scenario", row.scenario,
               "--stop-time", "0.5", "--tde-delay-steps", str(int(row.tde_delay_steps)),
               "--set", f"plant.m2={row['plant.m2']!r}", "--set", f"plant.F_c[1]={row['plant.F_c[1]']!r}",
               "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-plot", "--progress", "off"]
        subprocess.run(cmd, env=_env(), check=True, capture_output=True)
        (csv_path,) = out.glob("*.csv")
        series = read_csv(csv_path)
        meta = json.loads(csv_path.with_suffix(".json").read_text())
        assert meta["parameters"]["plant"]["m2"] == row["plant.m2"]
        expected = run_metrics(series, meta["parameters"]["controller"])
        for j, m in expected.items():
            for name, value in m.items():
                got = row[f"{name}[{j}]"]
                if value is None:
                    assert math.isnan(got), (name, j)
                else:
                    assert got == value, (row.run_id, name, j, got, value)


def test_a_diverging_run_is_a_row_and_the_study_goes_on(tmp_path, client, fmu_dir):
    path = tmp_path / "diverge.toml"
    path.write_text(f'fmu_dir = "{fmu_dir}"\ncontrollers = ["pid1", "tde_smc"]\nscenarios = ["sine"]\n'
                    'stop_time = 0.5\ndivergence_limit = 1.0\nsave_series = true\n'
                    '[grid]\n"plant.q_0[1]" = [-0.0873, 2.0]\n')
    df = run_study(path, client=client, out=tmp_path / "out")
    assert len(df) == 4
    status = dict(zip(zip(df["controller"], df["plant.q_0[1]"]), df["status"]))
    assert status == {("pid1", -0.0873): "ok", ("tde_smc", -0.0873): "ok",
                      ("pid1", 2.0): "diverged", ("tde_smc", 2.0): "diverged"}
    assert df[df["status"] == "diverged"]["message"].str.contains("1").all()
    # save_series: the files of `cable-cosim run` (run_stem names them), one folder per run
    for rid, status in zip(df["run_id"], df["status"]):
        files = sorted(p.name for p in (tmp_path / "out" / "series" / rid).iterdir())
        assert len(files) == 2 and files[0].endswith(".csv") and files[1].endswith(".json"), files
        assert files[0].endswith("_diverged.csv") == (status == "diverged")
    ok = df[df["status"] == "ok"].iloc[0]
    (csv_path,) = (tmp_path / "out" / "series" / ok.run_id).glob("*.csv")
    assert len(pd.read_csv(csv_path)) == 501


def test_a_sobol_study_ranks_its_parameters_with_salib(tmp_path, client, fmu_dir):
    path = tmp_path / "sobol.toml"
    path.write_text(f'fmu_dir = "{fmu_dir}"\ncontrollers = ["pid1"]\nscenarios = ["sine"]\nstop_time = 2.1\n'
                    '[monte_carlo]\nsamples = 2\nseed = 3\nsampling = "sobol"\n'
                    'plant.m2 = { uniform = [0.8, 1.2], relative = true }\n'
                    '"plant.F_v[1]" = { uniform = [2.5, 7.5] }\n')
    study = load_study(path)
    assert len(study.sample_ids[("pid1", "sine", ())]) == 2 * (2 + 2)  # Saltelli: N (D + 2) rows
    df = run_study(study, client=client, out=tmp_path / "out")
    assert (df["status"] == "ok").all()
    assert df["plant.m2"].between(0.8, 1.2).all() and df["plant.F_v[1]"].between(2.5, 7.5).all()
    summary = (tmp_path / "out" / "SUMMARY.md").read_text()
    assert "Sobol indices" in summary
    assert "| pid1 | sine | plant.m2 |" in summary.split("Sobol indices")[1]
    assert "| pid1 | sine | plant.F_v[1] |" in summary.split("Sobol indices")[1]


def test_saved_series_keep_the_studys_output_selection(tmp_path, client, fmu_dir):
    """save_series with output_interval, variables and format: each run's Parquet file holds the rows at
    t = k DT of the run (made again here in this process), the selected columns and their units; the metrics
    in runs.csv are those of the full-rate run."""
    import pyarrow.parquet as pq

    from master import RunSpec, run

    path = tmp_path / "series.toml"
    path.write_text(f'fmu_dir = "{fmu_dir}"\ncontrollers = ["pid1"]\nscenarios = ["sine"]\nstop_time = 0.2\n'
                    'save_series = true\noutput_interval = 0.05\nvariables = ["plant.q", "controller.tau[2]"]\n'
                    'format = "parquet"\n[grid]\n"plant.m2" = [1.0, 1.5]\n')
    df = run_study(path, client=client, out=tmp_path / "out")
    for _, row in df.iterrows():
        (data,) = (tmp_path / "out" / "series" / row.run_id).glob("*.parquet")
        table = pq.read_table(data)
        assert table.column_names == ["time", "plant.q[1]", "plant.q[2]", "controller.tau[2]"]
        spec = RunSpec(controller="pid1", stop_time=0.2, overrides={"plant.m2": row["plant.m2"]})
        full = run(spec, fmu_dir)
        expected = full.data[::50][:, [full.columns.index(c) for c in table.column_names]]
        assert np.array_equal(np.column_stack([table[c].to_numpy() for c in table.column_names]), expected)
        assert json.loads(table.schema.metadata[b"units"])["plant.q[1]"] == "rad"
        meta = json.loads(data.with_suffix(".json").read_text())
        assert meta["rows"] == 5 and meta["output"]["format"] == "parquet"
        assert row["rms_e[1]"] == meta["metrics"]["rms_e[1]"] == metrics_of(full)["rms_e[1]"]
