"""SIGINT, SIGTERM and SIGKILL sent to a real ``cable-cosim run`` process at several moments.

The moments are found from the run's files, not from timings: the rows
streamed into ``<out>/.cable-cosim-tmp/<pid>/rows.csv`` (the loop runs), and
the finished CSV renamed beside them (the loop has ended, the results are
being written).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from master.results.csv_file import read_csv
from tests.integration.stems import stem

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[2]
STEM = stem()  # the 20 s runs; other stop times: stem(stop_time=...)


def start(fmu_dir: Path, out: Path, cache: Path, *args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(cache))
    return subprocess.Popen([sys.executable, "-m", "master.cli", "run", "--fmu-dir", str(fmu_dir), "--out", str(out),
                             "--progress", "off", *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def wait_for(proc: subprocess.Popen, path: Path, min_size: int = 1) -> None:
    """Wait until ``path`` holds ``min_size`` bytes; fail if the process ends first."""
    while not (path.exists() and path.stat().st_size >= min_size):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.001)


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
    return proc.returncode, out, err


def check_partial(out: Path, name: str, status: str, plot: bool = True) -> dict:
    """The files of a run that ended with ``status``: rows complete, consecutive, and counted in the sidecar."""
    meta = json.loads((out / f"{name}.json").read_text())
    df = read_csv(out / f"{name}.csv")
    assert meta["status"] == status and meta["csv"] == f"{name}.csv"
    assert meta["rows"] == len(df) > 0
    assert meta["time_reached_s"] == df["time"].iloc[-1]
    np.testing.assert_allclose(np.diff(df["time"]), 1e-3, rtol=1e-9)
    assert np.isfinite(df.to_numpy()).all()
    assert (out / f"{name}_tracking_error.png").exists() == plot
    return meta


@pytest.fixture
def cache(tmp_path):
    return tmp_path / "cache"


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_in_the_loop_stops_at_a_step_and_keeps_the_complete_result(fmu_dir, tmp_path, cache, sig, code):
    out = tmp_path / "out"
    out.mkdir()
    complete = out / f"{STEM}.csv"
    complete.write_text("an earlier complete result\n")
    proc = start(fmu_dir, out, cache, "--stop-time", "20")
    wait_for(proc, out / ".cable-cosim-tmp" / str(proc.pid) / "rows.csv", 100_000)
    proc.send_signal(sig)
    rc, stdout, err = finish(proc)
    assert rc == code
    meta = check_partial(out, f"{STEM}_interrupted", "interrupted")
    assert 1000 <= meta["rows"] < 20001
    assert "Fatal" not in meta["message"] and "KeyboardInterrupt" not in meta["message"]
    assert complete.read_text() == "an earlier complete result\n"  # never replaced by a partial one
    assert err.strip().splitlines()[-1].startswith(f"interrupted by {sig.name}: stopped at t = ")
    assert "(interrupted)" in stdout.splitlines()[0] and "RMS tracking error" in stdout
    assert not (out / ".cable-cosim-tmp").exists()


def test_two_signals_2_ms_apart_lose_nothing(fmu_dir, tmp_path, cache):
    out = tmp_path / "out"
    proc = start(fmu_dir, out, cache, "--stop-time", "20")
    wait_for(proc, out / ".cable-cosim-tmp" / str(proc.pid) / "rows.csv", 50_000)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.002)
    proc.send_signal(signal.SIGINT)
    rc, _, err = finish(proc)
    assert rc == 130
    check_partial(out, f"{STEM}_interrupted", "interrupted")
    assert not (out / f"{STEM}.csv").exists()


def test_signals_while_the_results_are_written_leave_them_complete(fmu_dir, tmp_path, cache):
    out = tmp_path / "out"
    proc = start(fmu_dir, out, cache, "--stop-time", "4")
    name = stem(stop_time=4.0)
    wait_for(proc, out / ".cable-cosim-tmp" / str(proc.pid) / f"{name}.csv")  # the loop has ended
    proc.send_signal(signal.SIGINT)
    time.sleep(0.002)
    proc.send_signal(signal.SIGTERM)
    rc, _, err = finish(proc)
    assert rc == 130
    assert "SIGINT received while the results were written: they are complete" in err
    meta = check_partial(out, name, "ok")
    assert meta["rows"] == 4001


def test_a_killed_run_leaves_nothing_the_next_run_does_not_clean(fmu_dir, tmp_path, cache):
    out = tmp_path / "out"
    proc = start(fmu_dir, out, cache, "--stop-time", "20")
    work = out / ".cable-cosim-tmp" / str(proc.pid)
    wait_for(proc, work / "rows.csv", 50_000)
    proc.kill()
    proc.communicate()
    assert (work / "rows.csv").exists()  # what SIGKILL leaves
    stale_unpack = cache / "cable-cosim" / "fmu" / ".tmp-999999999-x"  # an unpacking cut short by a kill
    stale_unpack.mkdir()
    next_run = start(fmu_dir, out, cache, "--stop-time", "0.1", "--no-plot")
    rc, _, _ = finish(next_run)
    assert rc == 0
    name = stem(stop_time=0.1)
    assert sorted(p.name for p in out.iterdir()) == [f"{name}.csv", f"{name}.json"]
    entries = [p.name for p in (cache / "cable-cosim" / "fmu").iterdir() if p.is_dir()]
    assert len(entries) == 2 and all(len(e) == 64 for e in entries)  # sha256 of the two FMUs used
    assert not stale_unpack.exists()
