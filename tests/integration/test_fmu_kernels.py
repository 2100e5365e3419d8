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

from master.builder.fmus import build_all
from tests.integration.stems import stem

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
    """The closed loop of FMUs without the extension against the compiled one: the plant within 1e-12.

    The controllers' Grunwald-Letnikov sums run in another order in the two forms (numpy's
    dot and the compiled loop), so the laws' surfaces differ by rounding that the adaptive
    law integrates: 1e-9 of each column's largest magnitude on every other column.
    """
    python_env = {**os.environ, "CABLE_COSIM_KERNELS": "python", "PYTHONPATH": str(ROOT)}
    compiled_env = {k: v for k, v in os.environ.items() if k != "CABLE_COSIM_KERNELS"}
    python_dir = tmp_path / "fmus"
    subprocess.run([sys.executable, "-m", "master.cli", "build", "--out", str(python_dir)], env=python_env,
                   check=True, capture_output=True, timeout=600)
    assert extension_members(python_dir / "CablePlant.fmu") == []
    assert extension_members(python_dir / "PidFontsm.fmu") == []
    tables = {}
    for label, folder, env in (("compiled", fmu_dir, compiled_env), ("python", python_dir, python_env)):
        out = tmp_path / label
        p = subprocess.run([sys.executable, "-m", "master.cli", "run", "--fmu-dir", str(folder), "--out", str(out),
                            "--stop-time", "2", "--no-plot"], env={**env, "PYTHONPATH": str(ROOT)},
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        lines = (p.stdout + p.stderr).splitlines()
        assert not [ln for ln in lines if ln.startswith(("built ", "rebuilt "))]  # the folder's FMUs ran as built
        csv = out / f"{stem(stop_time=2.0)}.csv"
        with open(csv) as f:
            columns = f.readline().strip().split(",")
        tables[label] = np.loadtxt(csv, delimiter=",", skiprows=1)
    a, b = tables["compiled"], tables["python"]
    assert a.shape == b.shape == (2001, len(columns))
    states = ("plant.q[", "plant.dq[", "plant.theta[", "plant.dtheta[")
    plant = [j for j, c in enumerate(columns) if c.startswith(states)]
    assert len(plant) == 8
    assert np.abs(a[:, plant] - b[:, plant]).max() <= TOL
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    assert (np.abs(a - b).max(axis=0) <= 1e-9 * scale).all()


def test_two_builds_carry_the_same_extension(tmp_path):
    """The extension is compiled once per source and cached: every build carries the same bytes."""
    pytest.importorskip("numba", reason="without numba the FMUs carry no compiled kernels")
    a = build_all(tmp_path / "a", names={"CablePlant"}, log=None)["CablePlant"]
    b = build_all(tmp_path / "b", names={"CablePlant"}, log=None)["CablePlant"]
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        (m,) = extension_members(a)
        assert za.read(m) == zb.read(m)
