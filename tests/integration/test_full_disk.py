"""A full disk: run, compare and study refuse up front when the free space cannot hold their results (estimated
as rows x columns x bytes a value), and a disk that fills up while a run is written ends with one line; the
earlier results are kept either way. On a real 2 MB tmpfs where this process may mount one (root), else with
the free space and the write error injected."""
from __future__ import annotations

import errno
import os
import subprocess
from pathlib import Path

import pytest

import master.results.space as space
from master.cli.main import main
from master.results.data_file import DataWriter

pytestmark = pytest.mark.fmu


def _earlier(out: Path) -> dict[str, bytes]:
    out.mkdir(parents=True, exist_ok=True)
    (out / "earlier.csv").write_text("time\n0\n")
    return {p.name: p.read_bytes() for p in out.iterdir()}


def _one_line(err: str, start: str) -> None:
    assert err.startswith(start) and err.count("\n") == 1, err


@pytest.fixture
def tmpfs(tmp_path):
    """A 2 MB tmpfs mounted for the test (skipped where mounting is not allowed)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)],
                                           capture_output=True).returncode != 0:
        pytest.skip("no tmpfs can be mounted here (needs root)")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def test_a_run_that_does_not_fit_is_refused_before_anything_is_built(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    before = _earlier(out)
    monkeypatch.setattr(space, "free_bytes", lambda folder: 50_000)
    fmus = tmp_path / "fmus"
    assert main(["run", "--stop-time", "1", "--out", str(out), "--fmu-dir", str(fmus)]) == 2
    need = 1001 * 35 * 20 + 400_000  # rows x columns x bytes a value, and the sidecar and figure
    assert need == 1_100_700
    assert capsys.readouterr().err == (
        f"error: No space left on device: {out} has 50.0 kB free and the results need about 1.1 MB (1001 rows x 35 "
        "columns x 20 bytes a value, and the sidecar and figures); nothing was written, the earlier results there "
        "are kept\n")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before and not fmus.exists()
    assert main(["run", "--stop-time", "1", "--out", str(out), "--fmu-dir", str(fmus), "--output-interval", "0.1",
                 "--variables", "plant.q", "--format", "parquet"]) == 2  # 11 rows x 3 columns x 8 bytes
    assert "(11 rows x 3 columns x 8 bytes a value" in capsys.readouterr().err


def test_compare_and_study_that_do_not_fit_are_refused_before_anything_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(space, "free_bytes", lambda folder: 1_000_000)
    out = tmp_path / "compare"
    assert main(["compare", "--stop-time", "1", "--out", str(out), "--fmu-dir", str(tmp_path / "fmus"),
                 "--no-plot"]) == 2
    _one_line(capsys.readouterr().err, f"error: No space left on device: {out} has 1.0 MB free and the results need "
                                       "about ")
    study = tmp_path / "s.toml"
    study.write_text('controllers = ["pid1"]\nscenarios = ["sine"]\nstop_time = 5.0\nsave_series = true\n'
                     '[grid]\n"plant.m2" = [1.0, 1.5]\n')
    assert main(["study", str(study), "--out", str(tmp_path / "study"), "--fmu-dir", str(tmp_path / "fmus")]) == 2
    _one_line(capsys.readouterr().err, f"error: No space left on device: {tmp_path / 'study'} has 1.0 MB free and "
                                       "the results need about 5.5 MB (2 runs of 5001 rows x 27 columns x 20 bytes")
    assert not (tmp_path / "fmus").exists() and not list((tmp_path / "study").iterdir())


def test_a_disk_that_fills_up_during_the_run_ends_with_one_line_and_keeps_the_earlier_results(
        fmu_dir, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    before = _earlier(out)
    monkeypatch.setattr(space, "check_space", lambda *a, **k: None)  # as if the disk filled up after the check
    put = DataWriter._put
    calls = []

    def full(self, rows):  # the output process writes the first block, then the disk is full
        calls.append(len(rows))
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        put(self, rows)

    monkeypatch.setattr(DataWriter, "_put", full)
    assert main(["run", "--stop-time", "3", "--out", str(out), "--fmu-dir", str(fmu_dir), "--progress", "off"]) == 2
    _one_line(capsys.readouterr().err, f"error: No space left on device while writing into {out}: the results need "
                                       "about 2.5 MB (3001 rows x 35 columns x 20 bytes a value, and the sidecar and "
                                       "figures); nothing was written into it, the earlier results are kept")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no half file, no temporary folder


def test_on_a_real_2mb_tmpfs(fmu_dir, tmpfs, capsys, monkeypatch):
    out = tmpfs / "results"
    assert main(["run", "--stop-time", "0.5", "--out", str(out), "--fmu-dir", str(fmu_dir), "--progress", "off",
                 "--no-plot"]) == 0
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["run", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 2  # 20 s: about 14 MB
    _one_line(capsys.readouterr().err, f"error: No space left on device: {out} has ")
    monkeypatch.setattr(space, "check_space", lambda *a, **k: None)  # written anyway: the disk fills up
    assert main(["run", "--stop-time", "5", "--out", str(out), "--fmu-dir", str(fmu_dir), "--progress", "off"]) == 2
    _one_line(capsys.readouterr().err, f"error: No space left on device while writing into {out}: ")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert space.free_bytes(out) > 1_000_000  # the partial files are gone
