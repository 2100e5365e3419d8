"""A wheel built after ``python -m master.builder.kernels --in-place`` carries the compiled kernels.

Such a wheel is tagged for this platform, and a build from it takes the kernels it
carries: it compiles nothing (so it needs no numba).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from master.builder.kernels import file_name

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fmu_support", "plant_fmu", "controller_fmu", "signal_fmu", "master")

BUILD_WITHOUT_COMPILING = """
import sys, zipfile
import master.builder.kernels
master.builder.kernels._compiled = None  # compiling would fail: the kernels must be those installed
from master.builder.fmus import build_all
fmu = build_all(sys.argv[1], names={"CablePlant"}, log=None)["CablePlant"]
with zipfile.ZipFile(fmu) as z:
    (member,) = [n for n in z.namelist() if n.endswith(sys.argv[2])]
    sys.stdout.buffer.write(z.read(member))
"""


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A copy of the project with the compiled kernels written in place."""
    pytest.importorskip("numba", reason="numba (the 'fast' extra) compiles the kernels")
    copy = tmp_path_factory.mktemp("tree")
    for name in PACKAGES:
        shutil.copytree(ROOT / name, copy / name, ignore=shutil.ignore_patterns("__pycache__", "_compiled.*"))
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copyfile(ROOT / name, copy / name)
    subprocess.run([sys.executable, "-m", "master.builder.kernels", "--in-place"], cwd=copy, check=True,
                   capture_output=True, timeout=900, env={**os.environ, "PYTHONPATH": str(copy)})
    assert (copy / "plant_fmu" / file_name()).is_file()
    return copy


def test_the_wheel_carries_the_kernels_and_a_platform_tag(tree, tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(tree), "--no-deps", "-q", "-w", str(tmp_path)],
                   check=True, capture_output=True, timeout=900)
    (wheel,) = tmp_path.glob("*.whl")
    assert not wheel.name.endswith("-none-any.whl"), wheel.name
    with zipfile.ZipFile(wheel) as z:
        assert f"plant_fmu/{file_name()}" in z.namelist()


def test_a_build_takes_the_installed_kernels(tree, tmp_path):
    p = subprocess.run([sys.executable, "-c", BUILD_WITHOUT_COMPILING, str(tmp_path / "fmus"), file_name()],
                       cwd=tree, capture_output=True, timeout=600, env={**os.environ, "PYTHONPATH": str(tree)})
    assert p.returncode == 0, p.stderr.decode()[-2000:]
    assert p.stdout == (tree / "plant_fmu" / file_name()).read_bytes()
