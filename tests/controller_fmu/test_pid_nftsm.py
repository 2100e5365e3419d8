"""Van's adaptive PID-NFTSM control, eqs. (17)-(22) (controller_fmu.pid_nftsm)."""
from __future__ import annotations

import dataclasses
import math
import random

import pytest

from controller_fmu.base import INPUT_NAMES
from controller_fmu.pid_nftsm import PidNftsmLaw, PidNftsmParams
from fmu_support.paramspec import ParameterError
from tests.oracles.controller_laws import A1, A2, C1, C2, ETA, K0, KBAR, KD, KI, KP, sgn, van_ds3, van_first_two_samples

H = 1e-3


def inputs(qd, dqd, ddqd, q, dq, taul, ddql) -> list[float]:
    """Pairs in, flat INPUT_NAMES order (joint index fastest) out."""
    return [v for pair in (qd, dqd, ddqd, q, dq, taul, ddql) for v in pair]


def out_dict(law, values):
    return dict(zip(law.output_names(), values))


# ---------------------------------------------------------------- parameters

def test_defaults_are_table_1():
    # Table 1, "Van's Control (22)": a_bar_1 = a_bar_2 = diag(1,1), c_bar_1 = c_bar_2 = diag(1.25,1.25),
    # eta_bar = diag(0.6,0.6); "others remain the same as ours": K_p = diag(60,60), K_i = diag(0.4,0.5),
    # K_d = diag(4,2), k1 = diag(2,2), M_bar = diag(0.15,0.15), k_hat(t=0) = k1min = diag(1,1).
    p = PidNftsmParams()
    assert p.a_bar_1 == (1.0, 1.0) and p.a_bar_2 == (1.0, 1.0)
    assert p.c_bar_1 == (1.25, 1.25) and p.c_bar_2 == (1.25, 1.25)
    assert p.eta_bar == (0.6, 0.6)
    assert p.K_p == (60.0, 60.0) and p.K_i == (0.4, 0.5) and p.K_d == (4.0, 2.0)
    assert p.k_bar_2 == (2.0, 2.0)
    assert p.k_2_0 == (1.0, 1.0)
    assert p.M_bar == (0.15, 0.15)
    assert p.de_guard == 2.0 ** -52


def test_every_field_documented():
    for f in dataclasses.fields(PidNftsmParams):
        assert "eq" in f.metadata["description"], f.name
        assert f.metadata["unit"], f.name


@pytest.mark.parametrize("changes, name, value", [
    ({"c_bar_2": (2.0, 1.25)}, "c_bar_2[1]", "2.0"),
    ({"c_bar_2": (1.25, 1.0)}, "c_bar_2[2]", "1.0"),
    ({"c_bar_1": (1.25, 0.9), "c_bar_2": (1.25, 1.2)}, "c_bar_1[2]", "0.9"),
    ({"K_p": (-60.0, 60.0)}, "K_p[1]", "-60.0"),
    ({"K_d": (4.0, 0.0)}, "K_d[2]", "0.0"),
    ({"eta_bar": (0.6, math.nan)}, "eta_bar[2]", "nan"),
    ({"M_bar": (0.15, math.inf)}, "M_bar[2]", "inf"),
    ({"k_2_0": (0.0, 1.0)}, "k_2_0[1]", "0.0"),
    ({"de_guard": 0.0}, "de_guard", "0.0"),
    ({"a_bar_2": (1.0,)}, "a_bar_2", "(1.0,)"),
])
def test_invalid_parameters_raise(changes, name, value):
    with pytest.raises(ParameterError) as info:
        PidNftsmParams(**changes)
    assert name in str(info.value) and value in str(info.value)


def test_cross_check_c1_ge_c2():
    # (17) demands c_bar_1 > c_bar_2, Table 1 sets them equal: equality is accepted, c1 < c2 is not.
    PidNftsmParams(c_bar_1=(1.25, 1.25), c_bar_2=(1.25, 1.25))
    PidNftsmParams(c_bar_1=(1.5, 1.9), c_bar_2=(1.25, 1.5))
    with pytest.raises(ParameterError) as info:
        PidNftsmParams(c_bar_1=(1.2, 1.25), c_bar_2=(1.3, 1.25))
    msg = str(info.value)
    assert "c_bar_1[1] = 1.2" in msg and "c_bar_2[1] = 1.3" in msg


def test_outputs_metadata():
    law = PidNftsmLaw()
    assert law.name == "pid_nftsm"
    assert [o[0] for o in PidNftsmLaw.OUTPUTS] == ["tau", "u", "s3", "s4", "k_hat", "H_hat", "u_bar", "singular_term"]
    for base, desc, unit in PidNftsmLaw.OUTPUTS:
        assert "eq" in desc and unit, base
    assert dict((o[0], o[2]) for o in PidNftsmLaw.OUTPUTS)["tau"] == "N.m"
    assert len(law.evaluate([0.1] * len(INPUT_NAMES))) == len(law.output_names()) == 16


# ---------------------------------------------------------------- hand-computed samples

def test_first_two_samples_by_hand():
    # joint 1 with de < 0 and e < 0 at k = 0, joint 2 with de > 0; sign changes at k = 1.
    x0 = inputs(qd=(0.0, 0.0), dqd=(0.9163, 0.9163), ddqd=(0.0, 0.0), q=(0.0873, -0.0873),
                dq=(1.0472, 0.5), taul=(0.0, 0.0), ddql=(0.0, 0.0))
    x1 = inputs(qd=(0.001, 0.001), dqd=(0.9163, 0.9163), ddqd=(-0.01, -0.01), q=(0.0883, -0.0868),
                dq=(0.9, 0.95), taul=(1.2, -0.7), ddql=(3.0, -2.0))
    law = PidNftsmLaw(sample_period=H)
    got0 = out_dict(law, law.evaluate(x0))
    law.commit()
    got1 = out_dict(law, law.evaluate(x1))

    for j in (0, 1):
        n = f"[{j + 1}]"
        want0, want1 = van_first_two_samples(j, x0, x1, H)
        for key, want in want0.items():
            assert got0[key + n] == pytest.approx(want, rel=1e-12, abs=1e-15), (key, j, 0)
        for key, want in want1.items():
            assert got1[key + n] == pytest.approx(want, rel=1e-12, abs=1e-15), (key, j, 1)


def test_law_solves_s4_dynamics_with_signs():
    """The derivation: with ddq = u, Kp s3 + Ki int s3 + Kd ds3 = -int (k_hat + k_bar) sign(s4).

    ds3 is the analytic derivative of (17), de (1 + a1 c1 |e|^(c1-1)) + a2 c2 |de|^(c2-1) (ddqd - u),
    and the integrals at k = 0 are h s3 and h (k_hat + k_bar) sign(s4). Both signs of e and de.
    """
    rng = random.Random(3)
    for _ in range(200):
        law = PidNftsmLaw(sample_period=H)
        e = [rng.uniform(-0.5, 0.5) for _ in range(2)]
        de = [rng.uniform(-2.0, 2.0) for _ in range(2)]
        ddqd = [rng.uniform(-3.0, 3.0) for _ in range(2)]
        x = inputs(qd=(0.2, -0.1), dqd=(0.5, 0.4), ddqd=ddqd, q=(0.2 - e[0], -0.1 - e[1]),
                   dq=(0.5 - de[0], 0.4 - de[1]), taul=(0.3, 0.1), ddql=(1.0, -1.0))
        o = out_dict(law, law.evaluate(x))
        for j in (0, 1):
            n = f"[{j + 1}]"
            s3, s4, u = o["s3" + n], o["s4" + n], o["u" + n]
            e_j, de_j = x[j] - x[6 + j], x[2 + j] - x[8 + j]  # qd - q, dqd - dq
            ds3 = van_ds3(e_j, de_j, ddqd[j] - u)
            lhs = KP[j] * s3 + KI[j] * H * s3 + KD[j] * ds3
            rhs = -H * (K0 + KBAR) * sgn(s4)
            assert lhs == pytest.approx(rhs, abs=1e-9 * (1 + abs(KP[j] * s3))), (j, e_j, de_j)


def test_printed_22_sign_form_does_not_solve_it():
    # With de < 0 the printed |de|^(2-c2) (no sign) differs from the derived sig(de)^(2-c2).
    law = PidNftsmLaw(sample_period=H)
    e, de = 0.1, -0.5
    x = inputs(qd=(e, e), dqd=(de, de), ddqd=(0.0, 0.0), q=(0.0, 0.0), dq=(0.0, 0.0),
               taul=(0.0, 0.0), ddql=(0.0, 0.0))
    o = out_dict(law, law.evaluate(x))
    derived = o["u[1]"] - o["u_bar[1]"]
    assert derived == pytest.approx(-(0.5 ** 0.75) / (A2 * C2) * (1 + A1 * C1 * 0.1 ** 0.25), rel=1e-12)
    assert derived < 0.0  # the printed form would give the opposite sign


# ---------------------------------------------------------------- contract

def _random_inputs(rng):
    return [rng.uniform(-1.0, 1.0) for _ in range(len(INPUT_NAMES))]


def test_evaluate_is_idempotent():
    rng = random.Random(1)
    xs = [_random_inputs(rng) for _ in range(20)]
    a, b = PidNftsmLaw(), PidNftsmLaw()
    for x in xs:
        a.evaluate(_random_inputs(rng))
        a.evaluate([v * 3.0 for v in x])
        oa = a.evaluate(x)
        ob = b.evaluate(x)
        assert oa == ob
        a.commit()
        b.commit()


def test_commit_before_evaluate_raises_and_reset():
    law = PidNftsmLaw()
    with pytest.raises(RuntimeError):
        law.commit()
    x = _random_inputs(random.Random(5))
    first = law.evaluate(x)
    law.commit()
    assert law.evaluate(x) != first
    law.reset()
    assert law.evaluate(x) == first


def test_k_hat_non_decreasing_long_run():
    rng = random.Random(7)
    law = PidNftsmLaw(sample_period=H)
    prev_k = [1.0, 1.0]
    prev_s4 = None
    for _ in range(20000):
        o = law.evaluate(_random_inputs(rng))
        law.commit()
        k = o[8:10]
        if prev_s4 is not None:
            for j in (0, 1):
                assert k[j] >= prev_k[j]
                assert k[j] == pytest.approx(prev_k[j] + H * ETA * abs(prev_s4[j]), rel=1e-13)
        else:
            assert k == [1.0, 1.0]
        prev_k, prev_s4 = k, o[6:8]
    assert prev_k[0] > 1.0 and prev_k[1] > 1.0


# ---------------------------------------------------------------- singularity (ambiguity 5)

def _with_de(law, de1, de2):
    # de = dqd - dq exactly (dq = 0, so no rounding in the subtraction)
    x = inputs(qd=(0.01, 0.01), dqd=(de1, de2), ddqd=(0.0, 0.0), q=(0.0, 0.0), dq=(0.0, 0.0),
               taul=(0.0, 0.0), ddql=(0.0, 0.0))
    return out_dict(law, law.evaluate(x))


def test_singular_term_closed_form_and_blow_up():
    law = PidNftsmLaw()
    prev = 0.0
    for n in range(1, 13):
        de = 10.0 ** -n
        o = _with_de(law, de, -de)
        assert o["singular_term[1]"] == pytest.approx(de ** (1 - 1.25), rel=1e-12)
        assert o["singular_term[2]"] == o["singular_term[1]"]  # |de|: even in de
        assert o["singular_term[1]"] > prev
        prev = o["singular_term[1]"]
    assert _with_de(law, 1e-8, 1e-8)["singular_term[1]"] == pytest.approx(1e2, rel=1e-12)
    # Remark 3.4 with c_bar_2 = 1.5: 1e-8 -> 1e4, 1e-6 -> 1e3.
    law15 = PidNftsmLaw(PidNftsmParams(c_bar_1=(1.5, 1.5), c_bar_2=(1.5, 1.5)))
    o = _with_de(law15, 1e-8, 1e-6)
    assert o["singular_term[1]"] == pytest.approx(1e4, rel=1e-12)
    assert o["singular_term[2]"] == pytest.approx(1e3, rel=1e-12)
    # u_bar carries it: it grows like |de|^(1 - c2)
    r = _with_de(law, 1e-12, 1e-12)["u_bar[1]"] / _with_de(law, 1e-4, 1e-4)["u_bar[1]"]
    assert r == pytest.approx((1e-12 / 1e-4) ** -0.25, rel=1e-3)


def test_guard_only_at_exact_zero():
    law = PidNftsmLaw()
    o = _with_de(law, 0.0, -0.0)
    for j in ("[1]", "[2]"):
        assert o["singular_term" + j] == pytest.approx(2.0 ** (52 * 0.25))  # 8192
        for key in ("tau", "u", "u_bar"):
            assert math.isfinite(o[key + j])
    # not guarded for any non-zero de, however small (the singularity is reproduced)
    tiny = 5e-324
    o = _with_de(law, tiny, 1e-300)
    assert o["singular_term[1]"] == pytest.approx(tiny ** -0.25, rel=1e-12)
    assert o["singular_term[1]"] > 1e80
    assert o["singular_term[2]"] == pytest.approx(1e75, rel=1e-12)
    # the guard value is a parameter
    law2 = PidNftsmLaw(PidNftsmParams(de_guard=1e-8))
    assert _with_de(law2, 0.0, 0.0)["singular_term[1]"] == pytest.approx(1e2, rel=1e-12)


def test_printed_form_of_eq22_by_hand():
    """printed_form = 1: |de|^(2-c2) without sign(de), and (k_hat + k_bar) outside the integral of sign(s4)."""
    params = dataclasses.replace(PidNftsmParams(), printed_form=1)
    x0 = inputs(qd=(0.0, 0.0), dqd=(0.9163, 0.9163), ddqd=(0.0, 0.0), q=(0.0873, -0.0873),
                dq=(1.0472, 0.5), taul=(0.0, 0.0), ddql=(0.0, 0.0))
    x1 = inputs(qd=(0.001, 0.001), dqd=(0.9163, 0.9163), ddqd=(-0.01, -0.01), q=(0.0883, -0.0868),
                dq=(0.9, 0.95), taul=(1.2, -0.7), ddql=(3.0, -2.0))
    law = PidNftsmLaw(params, sample_period=H)
    got0 = out_dict(law, law.evaluate(x0))
    law.commit()
    got1 = out_dict(law, law.evaluate(x1))
    for j in (0, 1):
        n = f"[{j + 1}]"
        want0, want1 = van_first_two_samples(j, x0, x1, H, printed=True)
        assert got0["u_bar" + n] == pytest.approx(want0["u_bar"], rel=1e-12)
        assert got0["u" + n] == pytest.approx(want0["u"], rel=1e-12)
        assert got1["u_bar" + n] == pytest.approx(want1["u_bar"], rel=1e-12)
        assert got1["u" + n] == pytest.approx(want1["u"], rel=1e-12)
    # joint 1 has de < 0 at k = 0: the two forms differ there
    derived = PidNftsmLaw(sample_period=H)
    assert derived.evaluate(x0)[2] != pytest.approx(got0["u[1]"], rel=1e-6)


def test_printed_form_accepts_only_0_or_1():
    with pytest.raises(ParameterError, match=r"printed_form = 2 is not allowed: must be the integer 0 or 1"):
        PidNftsmParams(printed_form=2)
