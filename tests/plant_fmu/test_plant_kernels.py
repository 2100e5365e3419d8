"""The plant's two runs of one fast form: compiled (numba.pycc, as the FMUs carry it) and Python.

The compiled kernels must step the plant like the Python form (tolerance 1e-12 rad and
rad/s; the arithmetic is the same, so in practice they agree bit for bit), count the
same friction events, report divergence the same way, and fmu_support.compiled.load
must fall back to the Python form wherever the extension does not fit.
"""
from __future__ import annotations

import dataclasses
import importlib
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_support import compiled
from plant_fmu import CablePlantModel, PlantParams, kernels
from plant_fmu.dynamics import PlantDiverged
from tests.kernels import compiled_kernels
from tests.oracles.plant import H
from tests.plant_fmu.cases import SMOOTH_CASES, equilibrium, initial_state, reversal_profile

KERNELS = kernels.__file__
TOL = 1e-12  # rad, rad/s


@pytest.fixture(scope="module")
def fast(tmp_path_factory):
    return compiled_kernels(Path(KERNELS), tmp_path_factory.mktemp("plant_kernels"))


def trajectory(params, x0, taus, module):
    """States and outputs at t_k, and the friction counters, stepping with the fast form ``module``."""
    plant = CablePlantModel(params, fast=module)
    plant.state = [float(v) for v in x0]
    xs, ys = [list(plant.state)], [plant.outputs(0.0)]
    for k, (t1, t2) in enumerate(taus):
        plant.step(k * H, H, t1, t2)
        xs.append(plant.state)
        ys.append(plant.outputs((k + 1) * H))
    return np.array(xs), np.array(ys), plant.friction_stats


def cases():
    p = PlantParams()
    x_eq, g = equilibrium(p)
    yield "reversals_and_sticks", p, initial_state(p), reversal_profile(p, 3000)
    yield "held_at_rest", p, x_eq, [(g[0] + 2.0, g[1] - 1.0)] * 500
    yield "one_substep", dataclasses.replace(p, n_substeps=1), initial_state(p), reversal_profile(p, 1000)
    yield "seven_substeps", dataclasses.replace(p, n_substeps=7), initial_state(p), reversal_profile(p, 1000)
    yield "no_coulomb", dataclasses.replace(p, F_c=(0.0, 0.0)), initial_state(p), reversal_profile(p, 1000)
    for name, (x0, taus) in SMOOTH_CASES.items():
        yield name, p, x0, taus


@pytest.mark.parametrize("case", list(cases()), ids=lambda c: c[0])
def test_compiled_plant_steps_like_the_python_form(fast, case):
    _, params, x0, taus = case
    xs_py, ys_py, stats_py = trajectory(params, x0, taus, kernels)
    xs_c, ys_c, stats_c = trajectory(params, x0, taus, fast)
    assert np.abs(xs_c - xs_py).max() <= TOL
    assert np.abs(ys_c - ys_py).max() <= TOL * 1e3  # accelerations: rad/s2
    assert stats_c == stats_py


def test_the_reversal_case_exercises_the_event_path(fast):
    p = PlantParams()
    stats = trajectory(p, initial_state(p), reversal_profile(p, 3000), fast)[2]
    assert stats["stops"] > 0 and stats["releases"] > 0 and stats["event_path_substeps"] > 100


@pytest.mark.parametrize("tau", [1e300, float("nan"), float("inf")])
def test_both_forms_report_divergence_and_keep_the_state(fast, tau):
    for module in (kernels, fast):
        plant = CablePlantModel(PlantParams(), fast=module)
        with pytest.raises(PlantDiverged, match="the plant diverged in the step from t = "):
            for k in range(50):
                before = list(plant.state)
                plant.step(k * H, H, tau, 0.0)
        assert plant.state == before and np.isfinite(before).all()


def _package_copy(tmp_path, name, fast_file, edit=None, corrupt=False):
    """plant_fmu/kernels.py and a compiled extension in a fresh package ``name``; returns its kernels module."""
    pkg = tmp_path / name
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    source = open(KERNELS, encoding="utf-8").read()
    (pkg / "kernels.py").write_text(source + (edit or ""))
    target = pkg / fast_file.name
    if corrupt:
        target.write_bytes(b"\x7fELF not a library")
    else:
        shutil.copyfile(fast_file, target)
    sys.path.insert(0, str(tmp_path))
    try:
        return importlib.import_module(f"{name}.kernels")
    finally:
        sys.path.remove(str(tmp_path))


def test_load_picks_the_extension_only_where_it_fits(fast, tmp_path, monkeypatch):
    fast_file = Path(fast.__file__)
    good = _package_copy(tmp_path, "kernels_copy_good", fast_file)
    assert compiled.load(good) is not good and compiled.load(good).source_hash() == compiled.source_hash(
        open(good.__file__, "rb").read())
    stale = _package_copy(tmp_path, "kernels_copy_stale", fast_file, edit="\n# another source\n")
    assert compiled.load(stale) is stale
    broken = _package_copy(tmp_path, "kernels_copy_broken", fast_file, corrupt=True)
    assert compiled.load(broken) is broken
    monkeypatch.setenv(compiled.ENV, "python")
    assert compiled.load(good) is good
