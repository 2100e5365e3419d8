"""Ctrl-C in the middle of ``cable-cosim study`` (SIGINT to its process group: the study and its local
workers): exit status 130, only complete lines in runs.csv, study.json says interrupted, and ``--resume``
runs exactly the runs that are missing."""
from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from master.studies.spec import load_study
from master.studies.study import columns_of
from tests.master.planned import runs_of

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]

STUDY = """
controllers = ["pid_fontsm", "tde_smc"]
scenarios = ["sine", "triangle"]
stop_time = 1.0

[monte_carlo]
samples = 5
seed = 3
"controller.M_bar[1]" = { uniform = [0.9, 1.1], relative = true }
"""


def records(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text)))


def test_ctrl_c_stops_the_study_and_resume_finishes_it(fmu_dir, tmp_path):
    path = tmp_path / "sigint.toml"
    path.write_text(f'fmu_dir = "{fmu_dir}"\n' + STUDY)
    study = load_study(path)
    total = len(runs_of(study))
    assert total == 20
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "master.cli", "study", str(path), "--out", str(out), "--workers", "2"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    runs = out / "runs.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if runs.exists() and runs.read_text().count("\n") >= 4:  # the header and 3 runs
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the study ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert err.rstrip().endswith(f"interrupted: the finished runs are in {runs}; --resume continues the study")
    # Dask's worker processes may print their own KeyboardInterrupt; the study process itself prints none
    assert "master/cli/" not in err and "master/studies/study.py" not in err, err

    text = runs.read_text()
    assert text.endswith("\n")  # no line cut short
    lines = records(text)
    assert lines[0] == columns_of(study)
    assert all(len(r) == len(lines[0]) for r in lines[1:])
    done = [r[0] for r in lines[1:]]
    assert 3 <= len(done) < total and len(set(done)) == len(done)
    status = {r[0]: r[lines[0].index("status")] for r in lines[1:]}
    assert set(status.values()) == {"ok"}
    meta = json.loads((out / "study.json").read_text())
    assert meta["status"] == "interrupted" and meta["timing"]["runs_done"] == len(done)

    r = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"{total} runs, {len(done)} already in runs.csv, {total - len(done)} to run" in r.stderr
    after = runs.read_text()
    assert after.startswith(text)  # the lines written before the interruption are kept as they were
    final = records(after)[1:]
    ids = [row[0] for row in final]
    assert len(ids) == total and len(set(ids)) == total  # every run once
    assert set(ids) == {s["run_id"] for s in runs_of(study)}
    assert {row[lines[0].index("status")] for row in final} == {"ok"}
    meta = json.loads((out / "study.json").read_text())
    assert meta["status"] == "finished" and meta["resumed"] == len(done)
    assert meta["runs_submitted"] == meta["timing"]["runs_done"] == total - len(done)
