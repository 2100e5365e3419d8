"""PID-FONTSM law (eqs. 6-16): Table 1 defaults, parameter checks, hand-computed samples, contract."""
from __future__ import annotations

import dataclasses
import math
import tracemalloc

import numpy as np
import pytest

from controller_fmu.base import INPUT_NAMES, ControlLaw
from controller_fmu.pid_fontsm import PidFontsmLaw, PidFontsmParams
from fmu_support.paramspec import ParameterError, flatten
from tests.oracles.controller_laws import PID_FONTSM_TABLE_1, pid_fontsm_first_samples, pid_fontsm_reference_run

H = 1e-3
DEG = math.pi / 180.0


def test_defaults_equal_table_1():
    p = PidFontsmParams()
    for name, value in PID_FONTSM_TABLE_1.items():
        assert getattr(p, name) == pytest.approx(value, rel=1e-15), name
    assert p.memory_length == 1000
    # k_hat_1(0) = k_1min
    law = PidFontsmLaw(p, H)
    out = law.evaluate([0.0] * 14)
    assert out[8:10] == [1.0, 1.0]


def test_parameter_metadata():
    flat = list(flatten(PidFontsmParams()))
    names = [f.name for f in flat]
    assert names[:4] == ["a_1[1]", "a_1[2]", "a_2[1]", "a_2[2]"]
    assert "k_bar_1[2]" in names and names[-1] == "memory_length"
    for f in flat:
        assert f.description and f.unit
        assert "eq" in f.description, f.name
    units = {f.field: f.unit for f in flat}
    assert units["M_bar"] == "kg.m2" and units["K_i"] == "1/s" and units["K_d"] == "s" and units["K_p"] == "1"
    assert units["k_bar_1"] == units["k_1_min"] == units["k_1_max"] == "rad/s2"


@pytest.mark.parametrize("changes, fragments", [
    (dict(K_p=(-1.0, 60.0)), ["K_p[1]", "-1.0"]),
    (dict(K_d=(4.0, 0.0)), ["K_d[2]", "0.0"]),
    (dict(b_1=(1.2, 0.01)), ["b_1[1]", "1.2", "(0, 1)"]),
    (dict(b_2=(0.99, 0.0)), ["b_2[2]", "0.0"]),
    (dict(c_1=(0.8, -0.5)), ["c_1[2]", "-0.5"]),
    (dict(eta=(float("nan"), 1.0)), ["eta[1]", "nan"]),
    (dict(Phi=(0.1, float("inf"))), ["Phi[2]", "inf"]),
    (dict(M_bar=(0.15, "x")), ["M_bar[2]", "'x'"]),
    (dict(k_1_min=(5.0, 1.0), k_1_max=(3.0, 10.0)), ["k_1_min[1]", "5.0", "k_1_max[1]", "3.0"]),
    (dict(k_1_min=(1.0, 10.0)), ["k_1_min[2]", "10.0", "k_1_max[2]"]),
    (dict(memory_length=0), ["memory_length", "0"]),
    (dict(memory_length=100.5), ["memory_length", "100.5"]),
    (dict(memory_length=100001), ["memory_length", "100001", "100000"]),
    (dict(K_i=(0.4,)), ["K_i", "2 elements"]),
])
def test_invalid_parameters(changes, fragments):
    with pytest.raises(ParameterError) as info:
        dataclasses.replace(PidFontsmParams(), **changes)
    msg = str(info.value)
    assert msg.startswith("controller")
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_interface():
    assert issubclass(PidFontsmLaw, ControlLaw)
    assert PidFontsmLaw.name == "pid_fontsm"
    assert PidFontsmLaw.Params is PidFontsmParams
    assert [o[0] for o in PidFontsmLaw.OUTPUTS] == ["tau", "u", "s1", "s2", "k_hat", "H_hat"]
    assert PidFontsmLaw.output_names()[:3] == ("tau[1]", "tau[2]", "u[1]")
    assert len(INPUT_NAMES) == 14
    with pytest.raises(RuntimeError):
        PidFontsmLaw().commit()


# inputs [qd1, qd2, dqd1, dqd2, ddqd1, ddqd2, q1, q2, dq1, dq2, tau_L1, tau_L2, ddq_L1, ddq_L2]
X0 = [0.0, 0.0, 7 * math.pi / 24, 7 * math.pi / 24, 0.1, -0.2, -5 * DEG, 0.03, 60 * DEG, 0.5, 0.0, 0.3, 0.0, -1.0]
X1 = [0.00092, 0.00092, 0.9163, 0.9163, 0.12, -0.18, -0.0861, 0.0304, 1.05, 0.52, 1.2, -0.4, 3.0, 2.0]
X2 = [0.00184, 0.00184, 0.9162, 0.9162, 0.13, -0.17, -0.0850, 0.0309, 1.06, 0.55, 1.3, -0.5, 2.5, 1.5]


def test_first_two_samples_by_hand():
    p = PidFontsmParams()
    law = PidFontsmLaw(p, H)
    out0 = law.evaluate(X0)
    law.commit()
    out1 = law.evaluate(X1)
    law.commit()
    out2 = law.evaluate(X2)
    for i in range(2):
        exp0, exp1, khat_2 = pid_fontsm_first_samples(p, i, X0, X1, H)
        kmin, kmax, khat_1 = p.k_1_min[i], p.k_1_max[i], exp1[4]
        assert kmin < khat_1 < kmax  # so the next update uses beta(s2)
        for out, exp in ((out0, exp0), (out1, exp1)):
            got = [out[2 * m + i] for m in range(6)]
            assert got == pytest.approx(list(exp), rel=1e-11, abs=1e-12)
        assert out2[8 + i] == pytest.approx(khat_2, rel=1e-13)
    # the chosen inputs exercise both signs of e and a non-trivial k_hat
    assert out0[4] * out0[5] != 0.0 and out1[8] > 1.0


def test_matches_reference_with_short_window_and_other_parameters():
    p = dataclasses.replace(PidFontsmParams(), memory_length=17, b_1=(0.3, 0.6), b_2=(0.5, 0.2),
                            c_1=(0.5, 0.9), c_2=(0.7, 0.3), K_i=(2.0, 3.0), k_1_max=(1.5, 3.0), Phi=(5.0, 0.2))
    rng = np.random.default_rng(20)
    xs = [(rng.normal(size=14) * 0.3).tolist() for _ in range(80)]
    ref = pid_fontsm_reference_run(p, xs, H)
    law = PidFontsmLaw(p, H)
    for x, r in zip(xs, ref):
        out = law.evaluate(x)
        law.commit()
        np.testing.assert_allclose(out, r, rtol=1e-9, atol=1e-9)


def random_inputs(rng, n):
    base = rng.normal(size=(n, 14))
    base[:, 0:2] = np.cumsum(rng.normal(size=(n, 2)) * 0.01, axis=0)  # smooth-ish references
    base[:, 6:8] = base[:, 0:2] + rng.normal(size=(n, 2)) * 0.05
    return base.tolist()


def test_evaluate_is_idempotent():
    rng = np.random.default_rng(21)
    xs = random_inputs(rng, 400)
    a, b = PidFontsmLaw(), PidFontsmLaw()
    for x in xs:
        for _ in range(2):
            a.evaluate(rng.normal(size=14).tolist())
        out_a = a.evaluate(x)
        out_b = b.evaluate(x)
        assert out_a == out_b
        assert a.evaluate(x) == out_a  # a repeated evaluate gives the same outputs
        a.commit()
        b.commit()
    assert a.sample_count == b.sample_count == 400


def test_reset_restores_initial_state():
    rng = np.random.default_rng(22)
    xs = random_inputs(rng, 50)
    law = PidFontsmLaw()
    first = [law.evaluate(xs[0])]
    for x in xs:
        law.evaluate(x)
        law.commit()
    law.reset()
    assert law.evaluate(xs[0]) == first[0]


def test_long_random_run_is_finite_and_bounded():
    rng = np.random.default_rng(23)
    law = PidFontsmLaw()
    p = law.params
    xs = random_inputs(rng, 20000)
    outs = np.empty((len(xs), 12))
    for k, x in enumerate(xs):
        outs[k] = law.evaluate(x)
        law.commit()
    assert np.all(np.isfinite(outs))
    k_hat = outs[:, 8:10]
    assert np.all(k_hat >= np.array(p.k_1_min)) and np.all(k_hat <= np.array(p.k_1_max))
    # tau = M_bar u + H_hat (eq. 16) on every sample
    np.testing.assert_allclose(outs[:, 0:2], np.array(p.M_bar) * outs[:, 2:4] + outs[:, 10:12], rtol=1e-12,
                               atol=1e-9)


def test_memory_does_not_grow():
    rng = np.random.default_rng(24)
    law = PidFontsmLaw()
    xs = random_inputs(rng, 6000)
    for x in xs[:2000]:  # beyond the 1000-sample window
        law.evaluate(x)
        law.commit()
    state = law.get_state()
    nbytes = sum(v.nbytes for v in state.values() if isinstance(v, np.ndarray)) + len(state)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for x in xs[2000:]:
            law.evaluate(x)
            law.commit()
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert after - before < 4096, after - before
    state = law.get_state()
    assert sum(v.nbytes for v in state.values() if isinstance(v, np.ndarray)) + len(state) == nbytes
