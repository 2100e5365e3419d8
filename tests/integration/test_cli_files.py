"""The files of ``cable-cosim run`` and ``compare``: modes under the umask, stems, stale files."""
from __future__ import annotations

import json
import os
import stat
import subprocess
from pathlib import Path

import pytest

from master.results.csv_file import read_csv
from tests.integration import cli_process
from tests.integration.stems import stem

pytestmark = pytest.mark.fmu

STEM = stem(stop_time=0.05)  # the runs below are 0.05 s long


def cli(*args: str, umask: int = 0o022) -> subprocess.CompletedProcess:
    return cli_process.cli(*args, preexec_fn=lambda: os.umask(umask))


def run(fmu_dir: Path, out: Path, *args: str, umask: int = 0o022) -> subprocess.CompletedProcess:
    return cli("run", "--fmu-dir", str(fmu_dir), "--out", str(out), "--stop-time", "0.05", "--progress", "off",
               *args, umask=umask)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("umask, expected", [(0o022, 0o644), (0o077, 0o600)])
def test_run_files_honour_the_umask(fmu_dir, tmp_path, umask, expected):
    assert run(fmu_dir, tmp_path, umask=umask).returncode == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"{STEM}.csv", f"{STEM}.json", f"{STEM}_tracking_error.png"]
    assert {mode(tmp_path / n) for n in names} == {expected}


def test_compare_files_honour_the_umask(fmu_dir, tmp_path):
    proc = cli("compare", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path), "--stop-time", "0.05", "--no-plot",
               "--jobs", "2")
    assert proc.returncode == 0, proc.stderr
    files = [p for p in tmp_path.iterdir()]
    assert {p.suffix for p in files} == {".csv", ".json", ".md"}
    assert {mode(p) for p in files} == {0o644}


def test_overrides_get_their_own_stem_and_name_sets_it(fmu_dir, tmp_path):
    assert run(fmu_dir, tmp_path, "--no-plot").returncode == 0
    assert run(fmu_dir, tmp_path, "--no-plot", "--set", "plant.m2=1.5", "--set", "controller.K_p[1]=50").returncode == 0
    assert run(fmu_dir, tmp_path, "--no-plot", "--set", "controller.K_p[1]=50", "--set", "plant.m2=1.5").returncode == 0
    assert run(fmu_dir, tmp_path, "--no-plot", "--set", "plant.m2=1.25").returncode == 0
    assert run(fmu_dir, tmp_path, "--no-plot", "--name", "mine").returncode == 0
    stems = sorted(p.stem for p in tmp_path.glob("*.csv"))
    both = stem(stop_time=0.05, overrides={"controller.K_p[1]": 50.0, "plant.m2": 1.5})
    assert stems == sorted([STEM, both, stem(stop_time=0.05, overrides={"plant.m2": 1.25}), "mine"])
    overrides = json.loads((tmp_path / f"{both}.json").read_text())["config"]["overrides"]
    assert overrides == {"plant.m2": 1.5, "controller.K_p[1]": 50.0}
    assert json.loads((tmp_path / "mine.json").read_text())["csv"] == "mine.csv"


def test_every_setting_that_differs_from_the_defaults_gets_its_own_stem(fmu_dir, tmp_path):
    for args in ([], ["--coupling", "jacobi"], ["--tde-delay-steps", "2"], ["--step", "0.0005"]):
        assert run(fmu_dir, tmp_path, "--no-plot", *args).returncode == 0
    expected = [STEM, stem(stop_time=0.05, coupling="jacobi"), stem(stop_time=0.05, tde_delay_steps=2),
                stem(stop_time=0.05, step=0.0005)]
    assert sorted(p.stem for p in tmp_path.glob("*.csv")) == sorted(expected) and len(set(expected)) == 4
    proc = cli("run", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path), "--no-plot", "--progress", "off",
               "--stop-time", "20", "--step", "0.001")  # the defaults spelt out: the plain stem
    assert proc.returncode == 0 and (tmp_path / "sine_pid_fontsm.csv").is_file()


def test_every_run_removes_the_stale_files_of_its_name_set(fmu_dir, tmp_path):
    for ending in ("interrupted", "failed", "diverged"):
        for suffix in (".csv", ".json", "_tracking_error.png"):
            (tmp_path / f"{STEM}_{ending}{suffix}").write_text("stale")
    assert run(fmu_dir, tmp_path).returncode == 0
    assert (tmp_path / f"{STEM}_tracking_error.png").exists()
    assert run(fmu_dir, tmp_path, "--no-plot").returncode == 0  # the figure of the run before is stale
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{STEM}.csv", f"{STEM}.json"]
    # a run that diverges writes its own set, beside the complete result, and replaces its stale figure
    (tmp_path / "x_diverged_tracking_error.png").write_text("stale")
    bad = run(fmu_dir, tmp_path, "--no-plot", "--name", "x", "--stop-time", "2", "--divergence-limit", "10",
              "--set", "controller.M_bar[1]=50", "--set", "controller.M_bar[2]=50")
    assert bad.returncode == 2 and bad.stderr.startswith("error: run diverged: the plant diverged ")
    assert bad.stderr.count("\n") == 1, bad.stderr  # one line; the state and the FMU's log in the JSON
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{STEM}.csv", f"{STEM}.json", "x_diverged.csv",
                                                         "x_diverged.json"]
    meta = json.loads((tmp_path / "x_diverged.json").read_text())
    assert meta["status"] == "diverged" and meta["rows"] == len(read_csv(tmp_path / "x_diverged.csv"))
    divergence = meta["divergence"]
    assert divergence["t"] == meta["time_reached_s"]  # the step from the last row written is the one refused
    assert divergence["state"][divergence["variable"]] == divergence["value"] and len(divergence["state"]) >= 6
    assert f"{divergence['value']:.4g}" in meta["message"] and divergence["limit"] in meta["message"]
    assert len(meta["message"]) < 130 and meta["message"] in bad.stderr
    assert "PlantDiverged" in meta["fmu_log"] or divergence["variable"].startswith(("plant.q", "controller.tau"))


@pytest.mark.parametrize("flag", [["--progress"], ["--progress", "on"]])
def test_the_progress_bar_reaches_100_percent(fmu_dir, tmp_path, flag):
    proc = cli("run", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path), "--stop-time", "2.5", "--no-plot", *flag)
    assert proc.returncode == 0, proc.stderr
    last = proc.stderr.replace("\r", "\n").strip().splitlines()[-1]
    assert last.lstrip().startswith("100%") and "2.50k/2.50k" in last and "t = 2.500 s" in last, last
    assert cli("run", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path), "--stop-time", "0.05",
               "--progress", "off").stderr == ""
