"""A study's Monte Carlo draws (master.study_file) against the seeding rule of its documentation, reproduced here
with numpy's bit generator directly: parameter j of the file draws from PCG64(SeedSequence([seed, j])); a
``relative`` draw is a factor on the FMU's default. The parameters have defaults other than 1, so that a factor
that is not applied shows. Sobol designs map SALib's unit numbers by inverse CDF (checked with scipy)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from master.studies.spec import parse_study
from tests.master.planned import runs_of

SEED = 2024
N = 25
# defaults of Table 1 (and of the plant's section 4): l2 = 0.8 m, k_p[1] = 20000 N.m/rad, K_p[1] = 60 of the
# proposed law
L2, KP_PLANT, KP_LAW = 0.8, 20000.0, 60.0


def stream(j: int) -> np.random.Generator:
    """The generator of the file's j-th Monte Carlo parameter (0-based), built from the documented rule."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([SEED, j])))


def study(samples: int = N):
    return parse_study({
        "controllers": ["pid_fontsm", "tde_smc"], "scenarios": ["sine", "triangle"], "stop_time": 1.0,
        "monte_carlo": {
            "samples": samples, "seed": SEED,
            "plant": {"l2": {"uniform": [0.9, 1.1], "relative": True},                 # j = 0
                      "k_p[1]": {"lognormal": [0.05, 0.1], "relative": True},          # j = 1
                      "F_c[2]": {"normal": [5.0, 0.3]},                                # j = 2
                      "J[1]": {"lognormal": [math.log(0.5), 0.05]}},                   # j = 3
            "tde_delay_steps": {"uniform": [1, 4]},                                    # j = 4
        }}, "draws.toml")


def expected_draws(n: int) -> dict[str, np.ndarray]:
    return {
        "plant.l2": L2 * (0.9 + (1.1 - 0.9) * stream(0).random(n)),
        "plant.k_p[1]": KP_PLANT * np.exp(0.05 + 0.1 * stream(1).standard_normal(n)),
        "plant.F_c[2]": 5.0 + 0.3 * stream(2).standard_normal(n),
        "plant.J[1]": np.exp(math.log(0.5) + 0.05 * stream(3).standard_normal(n)),
        "tde_delay_steps": stream(4).integers(1, 5, size=n),
    }


def per_sample(st, name: str) -> dict[tuple[str, str], list[float]]:
    """(controller, scenario) -> the value of ``name`` in each sample's run, in sample order."""
    out: dict[tuple[str, str], list[float]] = {}
    for spec in sorted(runs_of(st), key=lambda s: s["sample"]):
        value = spec["tde_delay_steps"] if name == "tde_delay_steps" else spec["overrides"][name]
        assert spec["varied"][name] == value
        out.setdefault((spec["controller"], spec["scenario"]), []).append(value)
    return out


@pytest.fixture(scope="module")
def drawn():
    return study()


@pytest.mark.parametrize("name", ["plant.l2", "plant.k_p[1]", "plant.F_c[2]", "plant.J[1]", "tde_delay_steps"])
def test_each_run_gets_the_seeded_draw(drawn, name):
    expected = expected_draws(N)[name]
    cells = per_sample(drawn, name)
    assert len(cells) == 4  # the same draws (common random numbers) for every controller and scenario
    for values in cells.values():
        assert len(values) == N
        assert np.asarray(values, dtype=float) == pytest.approx(expected, rel=1e-14)


def test_relative_draws_are_factors_on_the_default(drawn):
    l2 = np.asarray(per_sample(drawn, "plant.l2")[("pid_fontsm", "sine")])
    assert (0.9 * L2 <= l2).all() and (l2 <= 1.1 * L2).all() and np.ptp(l2) > 0.1 * L2
    assert not ((0.9 <= l2) & (l2 <= 1.1)).any()  # not the bare factors
    kp = np.asarray(per_sample(drawn, "plant.k_p[1]")[("tde_smc", "triangle")])
    # ln(k_p / 20000) ~ N(0.05, 0.1): 25 draws lie within 4 sigma
    assert np.abs(np.log(kp / KP_PLANT) - 0.05).max() < 0.4


def test_a_relative_controller_gain_is_a_factor_on_the_laws_default():
    st = parse_study({"controllers": ["pid_fontsm"], "scenarios": ["sine"], "stop_time": 1.0,
                      "monte_carlo": {"samples": 10, "seed": SEED,
                                      "controller": {"K_p[1]": {"normal": [1.0, 0.1], "relative": True}}}})
    got = [s["overrides"]["controller.K_p[1]"] for s in sorted(runs_of(st), key=lambda s: s["sample"])]
    assert np.asarray(got) == pytest.approx(KP_LAW * (1.0 + 0.1 * stream(0).standard_normal(10)), rel=1e-14)


def test_more_samples_keep_the_earlier_draws(drawn):
    fewer = study(10)
    for name in ("plant.l2", "plant.k_p[1]", "tde_delay_steps"):
        assert per_sample(fewer, name)[("pid_fontsm", "sine")] == per_sample(drawn, name)[("pid_fontsm", "sine")][:10]
    assert {s["run_id"] for s in runs_of(fewer)} <= {s["run_id"] for s in runs_of(drawn)}


def test_a_sobol_design_maps_salibs_numbers_by_inverse_cdf():
    sobol = pytest.importorskip("SALib.sample.sobol")
    st = parse_study({"controllers": ["pid1"], "scenarios": ["sine"], "stop_time": 1.0,
                      "monte_carlo": {"samples": 8, "seed": 3, "sampling": "sobol",
                                      "plant": {"l2": {"uniform": [0.9, 1.1], "relative": True},
                                                "F_c[1]": {"normal": [5.0, 0.5]},
                                                "k_p[1]": {"lognormal": [0.0, 0.1], "relative": True}}}})
    problem = {"num_vars": 3, "names": ["plant.l2", "plant.F_c[1]", "plant.k_p[1]"], "bounds": [[0.0, 1.0]] * 3}
    u = sobol.sample(problem, 8, calc_second_order=False, scramble=True, seed=3)
    assert len(u) == 8 * (3 + 2)
    expected = np.column_stack([L2 * (0.9 + 0.2 * u[:, 0]),
                                stats.norm.ppf(u[:, 1], loc=5.0, scale=0.5),
                                KP_PLANT * stats.lognorm.ppf(u[:, 2], s=0.1, scale=1.0)])
    by_id = {s["run_id"]: s for s in runs_of(st)}
    design = [by_id[r]["overrides"] for r in st.sample_ids[("pid1", "sine", ())]]
    got = np.array([[d["plant.l2"], d["plant.F_c[1]"], d["plant.k_p[1]"]] for d in design])
    assert got == pytest.approx(expected, rel=1e-12)
