"""Every subcommand with bad paths: one line on stderr, exit 2, no traceback, nothing built or run.

The tests run as root in CI containers, where permissions do not stop a
write; an unwritable place is therefore a path below a regular file.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(cwd / "cache"))
    return subprocess.run([sys.executable, "-m", "master.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


BAD = [
    (["build", "--out", "afile"], "--out afile is not allowed: it is an existing file; give a folder"),
    (["build", "--out", "afile/x"], "--out afile/x is not allowed: it cannot be created (afile is a file, not a "
                                    "folder)"),
    (["run", "--out", "afile"], "--out afile is not allowed: it is an existing file; give a folder"),
    (["run", "--out", "afile/x"], "--out afile/x is not allowed: it cannot be created"),
    (["run", "--fmu-dir", "afile"], "--fmu-dir afile is not allowed: it is an existing file; give a folder"),
    (["run", "--fmu-dir", "afile/x/y"], "--fmu-dir afile/x/y is not allowed: it cannot be created"),
    (["compare", "--out", "afile"], "--out afile is not allowed: it is an existing file; give a folder"),
    (["compare", "--fmu-dir", "afile/x"], "--fmu-dir afile/x is not allowed: it cannot be created"),
    (["export-ssp", "--out", "adir"], "--out adir is not allowed: it is an existing folder; give a file name"),
    (["export-ssp", "--out", "afile/loop.ssp"], "--out afile/loop.ssp: its folder afile is not allowed"),
    (["export-ssp", "--fmu-dir", "afile"], "--fmu-dir afile is not allowed: it is an existing file"),
    (["export-container", "--out", "adir"], "--out adir is not allowed: it is an existing folder; give a file name"),
    (["export-container", "--out", "afile/loop.fmu"], "its folder afile is not allowed"),
    (["info", "nope.fmu"], "nope.fmu: no such file"),
    (["info", "afile"], "afile is not allowed: it is not an FMU (not a zip archive)"),
    (["info", "adir"], "adir is not allowed: it is a folder; give an .fmu file"),
    (["info", "azip.fmu"], "azip.fmu is not allowed: it is not a readable FMU"),
    (["run", "--set", "plant.m2=1.5", "--set", "plant.m2=2"], "--set plant.m2 is not allowed twice"),
    (["run", "--name", "a/b"], "--name 'a/b' is not allowed"),
    (["study", "nope.toml", "--out", "afile"], "--out afile is not allowed: it is an existing file; give a folder"),
    (["study", "nope.toml", "--out", "afile/x"], "--out afile/x is not allowed: it cannot be created"),
    (["study", "nope.toml", "--out", "results", "--fmu-dir", "afile"], "--fmu-dir afile is not allowed"),
    (["study", "nope.toml", "--out", "adir"], "study file nope.toml: cannot be read"),
    (["study", "afile", "--out", "adir"], "study file afile: not valid TOML"),
]


@pytest.mark.parametrize("args, message", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_a_bad_path_is_one_line_and_exit_2(tmp_path, args, message):
    import zipfile
    (tmp_path / "afile").write_text("a regular file\n")
    (tmp_path / "adir").mkdir()
    with zipfile.ZipFile(tmp_path / "azip.fmu", "w") as z:
        z.writestr("readme.txt", "no modelDescription.xml")
    fmus = ["--fmu-dir", "fresh_fmus"] if args[0] in ("run", "compare", "export-ssp") and "--fmu-dir" not in args \
        else []
    proc = cli(*args, *fmus, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], proc.stderr
    assert not (tmp_path / "fresh_fmus").exists()  # nothing was built
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == ["adir", "afile", "azip.fmu"]


@pytest.mark.fmu
def test_info_into_a_closed_pipe_ends_quietly(fmu_dir, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "master.cli", "info", str(fmu_dir / "CablePlant.fmu")],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the first line ('| head -0')
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 2
    assert err == ""


@pytest.mark.parametrize("command", ["build", "run", "compare", "info"])
def test_help_states_each_default_once(tmp_path, command):
    proc = cli(command, "--help", cwd=tmp_path)
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())
    assert "(default: None)" not in text
    assert text.count("(default: one per core)") == (command == "compare")


@pytest.mark.parametrize("args, code", [(["run", "--no-such-option"], 2), (["run", "--he"], 0), (["run", "-h"], 0)])
def test_run_whose_options_do_not_parse_ends_at_once(tmp_path, args, code):
    """``run`` forks its output process before it parses the options; a usage error or --help (here
    abbreviated) ends the command and that process at once, nothing written."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-m", "master.cli", *args], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr
    if code:
        assert proc.stderr == ("cable-cosim run: error: unrecognized arguments: --no-such-option "
                               "(cable-cosim run --help lists the options)\n")
    else:
        assert proc.stdout.startswith("usage: cable-cosim run")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == []


@pytest.mark.parametrize("args, says", [
    ([], "cable-cosim: error: the following arguments are required: COMMAND"),
    (["run", "--stop-time", "x"], "cable-cosim run: error: argument --stop-time: invalid float value: 'x'"),
    (["run", "--coupling", "gs"], "cable-cosim run: error: argument --coupling: invalid choice: 'gs'"),
    (["compare", "--jobs"], "cable-cosim compare: error: argument --jobs: expected one argument"),
    (["study"], "cable-cosim study: error: the following arguments are required: study"),
    (["compare", "--jobs", "0"], "cable-cosim compare: error: argument --jobs: '0' is not allowed: must be an "
                                 "integer >= 1"),
    (["study", "s.toml", "--workers", "0"], "cable-cosim study: error: argument --workers: '0' is not allowed"),
    (["tune", "f.toml", "--workers", "two"], "cable-cosim tune: error: argument --workers: 'two' is not allowed"),
])
def test_a_usage_error_is_one_line_naming_the_option(tmp_path, args, says):
    proc = subprocess.run([sys.executable, "-m", "master.cli", *args], cwd=tmp_path, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=30)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(says), proc.stderr
    assert proc.stderr.endswith(f"({says.split(':')[0]} --help lists the options)\n")


@pytest.mark.fmu
@pytest.mark.parametrize("args", [["run"], ["run", "--no-plot"], ["compare"]])
def test_without_pyarrow_a_command_that_writes_csvs_says_so_in_one_line_before_it_runs(fmu_dir, tmp_path, args):
    """pyarrow formats the results CSV. Where it cannot be imported, ``run`` and ``compare`` end with one
    line and exit 2 before they simulate anything (an hour of simulated time would outlast the time limit),
    and write no file."""
    shadow = tmp_path / "shadow" / "pyarrow"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text('raise ImportError("pyarrow is broken here")\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path / "shadow"), str(ROOT)]),
               XDG_CACHE_HOME=str(tmp_path / "cache"))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "master.cli", *args, "--fmu-dir", str(fmu_dir), "--out", str(out),
                           "--stop-time", "3600"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines == ["error: pyarrow, which writes the results CSV, cannot be imported (pyarrow is broken here); "
                     "install it with: python -m pip install pyarrow"], proc.stderr
    assert not out.exists() or not [p for p in out.rglob("*") if p.is_file()]
