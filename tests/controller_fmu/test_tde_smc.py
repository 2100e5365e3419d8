"""TDE-based sliding-mode control, eq. (33) (controller_fmu.tde_smc)."""
from __future__ import annotations

import dataclasses
import random

import pytest

from controller_fmu.base import INPUT_NAMES
from controller_fmu.tde_smc import TdeSmcLaw, TdeSmcParams
from fmu_support.paramspec import ParameterError
from tests.oracles.controller_laws import tde_smc_sample

H = 1e-3


def inputs(qd, dqd, ddqd, q, dq, taul, ddql) -> list[float]:
    return [v for pair in (qd, dqd, ddqd, q, dq, taul, ddql) for v in pair]


def test_defaults_are_table_1():
    # Table 1, TDE-based SM control: lambda_1 = diag(2,2), K = diag(1,1), phi = diag(0.1, 0.05),
    # "others remain the same as ours": M_bar = diag(0.15, 0.15).
    assert dataclasses.asdict(TdeSmcParams()) == dict(
        lambda_1=(2.0, 2.0), K=(1.0, 1.0), phi=(0.1, 0.05), M_bar=(0.15, 0.15))
    # section 4.1: lambda_1 = a_1 + a_2 = 1 + 1
    assert TdeSmcParams().lambda_1 == (1.0 + 1.0, 1.0 + 1.0)


def test_metadata():
    assert TdeSmcLaw.name == "tde_smc"
    assert [o[0] for o in TdeSmcLaw.OUTPUTS] == ["tau", "u", "s", "H_hat"]
    for f in dataclasses.fields(TdeSmcParams):
        assert "eq" in f.metadata["description"] and f.metadata["unit"], f.name
    for _base, desc, unit in TdeSmcLaw.OUTPUTS:
        assert "eq" in desc and unit


@pytest.mark.parametrize("changes, name, value", [
    ({"phi": (0.0, 0.05)}, "phi[1]", "0.0"),
    ({"lambda_1": (2.0, -2.0)}, "lambda_1[2]", "-2.0"),
    ({"K": (float("nan"), 1.0)}, "K[1]", "nan"),
    ({"M_bar": (0.15, 0.0)}, "M_bar[2]", "0.0"),
])
def test_invalid_parameters_raise(changes, name, value):
    with pytest.raises(ParameterError) as info:
        TdeSmcParams(**changes)
    assert name in str(info.value) and value in str(info.value)


def test_first_two_samples_by_hand():
    law = TdeSmcLaw(sample_period=H)
    lam, K, phi, M = (2.0, 2.0), (1.0, 1.0), (0.1, 0.05), 0.15
    samples = [
        inputs((0.0, 0.0), (0.9163, 0.9163), (0.1, -0.2), (-0.0873, -0.0873), (1.0472, 1.0472),
               (0.0, 0.0), (0.0, 0.0)),
        inputs((0.001, 0.001), (0.9163, 0.9160), (0.11, -0.21), (-0.0860, -0.0862), (0.95, 0.92),
               (1.5, -0.5), (4.0, 3.0)),
    ]
    for x in samples:
        o = law.evaluate(x)
        law.commit()
        for j in (0, 1):
            s, u, hhat, tau = tde_smc_sample(x, j, lam[j], K[j], phi[j], M)
            assert o[4 + j] == pytest.approx(s, rel=1e-12)
            assert o[2 + j] == pytest.approx(u, rel=1e-12)
            assert o[6 + j] == pytest.approx(hhat, rel=1e-12)
            assert o[j] == pytest.approx(tau, rel=1e-12)


@pytest.mark.parametrize("j, phi", [(0, 0.1), (1, 0.05)])
def test_saturation_boundary(j, phi):
    law = TdeSmcLaw()
    K = 1.0

    def switching(s):
        # e = 0, ddqd = 0, no TDE: u = lambda_1 de + K sat(s/phi) with s = de
        x = inputs((0.0, 0.0), (s, s), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        o = law.evaluate(x)
        assert o[4 + j] == s
        return o[2 + j] - 2.0 * s

    for frac in (-0.999, -0.5, -0.1, 0.0, 0.1, 0.5, 0.999):
        assert switching(frac * phi) == pytest.approx(K * frac, rel=1e-9, abs=1e-15)  # linear inside
    for frac in (1.0, 1.001, 2.0, 10.0, 1e6):
        assert switching(frac * phi) == pytest.approx(K, rel=1e-9)
        assert switching(-frac * phi) == pytest.approx(-K, rel=1e-9)


def test_stateless_and_idempotent():
    rng = random.Random(4)
    a, b = TdeSmcLaw(), TdeSmcLaw()
    x = [rng.uniform(-1, 1) for _ in INPUT_NAMES]
    first = b.evaluate(x)
    for _ in range(20):
        a.evaluate([rng.uniform(-1, 1) for _ in INPUT_NAMES])
        assert a.evaluate(x) == first
        a.commit()
    with pytest.raises(RuntimeError):
        a.commit()
