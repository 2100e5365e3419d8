"""The FMUs carry the compiled kernels and fall back to the Python form wherever those do not fit.

Built with numba installed (the 'fast' extra), the plant FMU carries its package's
``_compiled`` extension next to ``kernels.py``; built with ``CABLE_COSIM_KERNELS=python``
it carries none. Both, and an FMU whose extension is not loadable, run the same model:
results within 1e-12 rad of each other.
"""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from master.build import build_all

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-12


def extension_members(fmu: Path) -> list[str]:
    with zipfile.ZipFile(fmu) as z:
        return [n for n in z.namelist() if n.rpartition("/")[2].startswith("_compiled.")]


def plant_outputs(fmu: Path) -> np.ndarray:
    """The plant FMU alone for 2 s with tau = 0 (fmpy.simulate_fmu), every output."""
    res = simulate_fmu(str(fmu), stop_time=2.0, step_size=1e-3, output_interval=1e-3)
    return np.column_stack([res[n] for n in res.dtype.names[1:]])


def test_fmus_carry_the_compiled_kernels_of_their_package(fmu_dir):
    pytest.importorskip("numba", reason="without numba the FMUs carry no compiled kernels")
    plant = extension_members(fmu_dir / "CablePlant.fmu")
    assert len(plant) == 1 and "_CablePlant_plant_fmu/" in plant[0]
    assert extension_members(fmu_dir / "Reference.fmu") == []


def test_an_fmu_without_a_fitting_extension_runs_the_python_form(fmu_dir, tmp_path):
    pytest.importorskip("numba", reason="without numba the FMUs carry no compiled kernels")
    good = fmu_dir / "CablePlant.fmu"
    broken = tmp_path / "CablePlant.fmu"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(broken, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.rpartition("/")[2].startswith("_compiled."):
                data = b"\x7fELF built for another machine"
            zout.writestr(item, data)
    a, b = plant_outputs(good), plant_outputs(broken)
    assert a.shape == b.shape == (2001, 12)
    assert np.abs(a - b).max() <= TOL


def test_fmus_built_without_numba_give_the_same_closed_loop(fmu_dir, tmp_path):
    env = {**os.environ, "CABLE_COSIM_KERNELS": "python", "PYTHONPATH": str(ROOT)}
    python_dir = tmp_path / "fmus"
    subprocess.run([sys.executable, "-m", "master.cli", "build", "--out", str(python_dir)], env=env, check=True,
                   capture_output=True, timeout=600)
    assert extension_members(python_dir / "CablePlant.fmu") == []
    tables = {}
    for label, folder in (("compiled", fmu_dir), ("python", python_dir)):
        out = tmp_path / label
        subprocess.run([sys.executable, "-m", "master.cli", "run", "--fmu-dir", str(folder), "--out", str(out),
                        "--stop-time", "2", "--no-plot"], env={**os.environ, "PYTHONPATH": str(ROOT)},
                       check=True, capture_output=True, timeout=600)
        tables[label] = np.loadtxt(out / "sine_pid_fontsm.csv", delimiter=",", skiprows=1)
    assert tables["compiled"].shape == tables["python"].shape == (2001, tables["python"].shape[1])
    assert np.abs(tables["compiled"] - tables["python"]).max() <= TOL


def test_two_builds_carry_the_same_extension(tmp_path):
    """The extension is compiled once per source and cached: every build carries the same bytes."""
    pytest.importorskip("numba", reason="without numba the FMUs carry no compiled kernels")
    a = build_all(tmp_path / "a", names={"CablePlant"}, log=None)["CablePlant"]
    b = build_all(tmp_path / "b", names={"CablePlant"}, log=None)["CablePlant"]
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        (m,) = extension_members(a)
        assert za.read(m) == zb.read(m)
