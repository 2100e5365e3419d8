"""PID-FONTSM law (eqs. 6-16): Table 1 defaults, parameter checks, hand-computed samples, contract."""
from __future__ import annotations

import dataclasses
import math
import pathlib
import tracemalloc

import numpy as np
import pytest
from scipy.special import binom

from controller_fmu.base import INPUT_NAMES, ControlLaw
from controller_fmu.pid_fontsm import PidFontsmLaw, PidFontsmParams
from fmu_support.paramspec import ParameterError, flatten

H = 1e-3
DEG = math.pi / 180.0

# Table 1, "Our Control (16)", written out from the paper:
# a1 = a2 = diag(1,1), b1 = 0.01 diag(1,1), b2 = diag(0.99,0.99), c1 = c2 = diag(0.8,0.8),
# Kp = diag(60,60), Ki = diag(0.4,0.5), Kd = diag(4,2), k1 = diag(2,2) (= k_bar_1), eta = diag(1,1),
# Phi = 0.1 diag(1,1), Delta = 0.01 diag(4,4), k1min = diag(1,1), k1max = diag(10,10), Mbar = diag(0.15,0.15),
# k_hat_1(t=0) = k1min.
TABLE_1 = dict(
    a_1=(1.0, 1.0), a_2=(1.0, 1.0), b_1=(0.01, 0.01), b_2=(0.99, 0.99), c_1=(0.8, 0.8), c_2=(0.8, 0.8),
    K_p=(60.0, 60.0), K_i=(0.4, 0.5), K_d=(4.0, 2.0), k_bar_1=(2.0, 2.0), eta=(1.0, 1.0), Phi=(0.1, 0.1),
    Delta=(0.04, 0.04), k_1_min=(1.0, 1.0), k_1_max=(10.0, 10.0), M_bar=(0.15, 0.15),
)


def test_defaults_equal_table_1():
    p = PidFontsmParams()
    for name, value in TABLE_1.items():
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


def sig(x, c):
    return math.copysign(abs(x) ** c, x) if x != 0 else 0.0


def sgn(x):
    return (x > 0) - (x < 0)


def gl_w(alpha, j):
    """Grunwald-Letnikov weight (-1)^j binom(alpha, j), from scipy (independent of the code under test)."""
    return (-1.0) ** j * float(binom(alpha, j))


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
        a1, a2, b1, b2, c1, c2 = p.a_1[i], p.a_2[i], p.b_1[i], p.b_2[i], p.c_1[i], p.c_2[i]
        Kp, Ki, Kd, kbar, Mbar = p.K_p[i], p.K_i[i], p.K_d[i], p.k_bar_1[i], p.M_bar[i]
        eta, Phi, Delta, kmin, kmax = p.eta[i], p.Phi[i], p.Delta[i], p.k_1_min[i], p.k_1_max[i]
        al1, al2 = b1, b2 - 1.0  # orders of the two operators of (6)

        # ---- sample k = 0 (zero history, no backward differences yet)
        e0, de0 = X0[i] - X0[6 + i], X0[2 + i] - X0[8 + i]
        g1_0, g2_0 = sig(e0, c1), sig(e0, c2)
        y1_0 = H ** -al1 * g1_0
        y2_0 = H ** -al2 * g2_0
        s1_0 = de0 + a1 * y1_0 + a2 * y2_0
        Is1_0 = H * s1_0
        s2_0 = Kp * s1_0 + Ki * Is1_0 + Kd * 0.0
        khat_0 = kmin
        Iks_0 = H * (khat_0 + kbar) * sgn(s2_0)
        u_0 = X0[4 + i] + 0.0 + 0.0 + (Kp * s1_0 + Ki * Is1_0 + Iks_0) / Kd
        H_0 = X0[10 + i] - Mbar * X0[12 + i]
        tau_0 = Mbar * u_0 + H_0
        # k_hat at k_min: rate eta |s2|
        khat_1 = min(max(khat_0 + H * eta * abs(s2_0), kmin), kmax)

        # ---- sample k = 1
        e1, de1 = X1[i] - X1[6 + i], X1[2 + i] - X1[8 + i]
        g1_1, g2_1 = sig(e1, c1), sig(e1, c2)
        y1_1 = H ** -al1 * (gl_w(al1, 0) * g1_1 + gl_w(al1, 1) * g1_0)
        y2_1 = H ** -al2 * (gl_w(al2, 0) * g2_1 + gl_w(al2, 1) * g2_0)
        D1 = (y1_1 - y1_0) / H
        D2 = (y2_1 - y2_0) / H
        s1_1 = de1 + a1 * y1_1 + a2 * y2_1
        Is1_1 = Is1_0 + H * s1_1
        ds1_1 = (s1_1 - s1_0) / H
        s2_1 = Kp * s1_1 + Ki * Is1_1 + Kd * ds1_1
        Iks_1 = Iks_0 + H * (khat_1 + kbar) * sgn(s2_1)
        u_1 = X1[4 + i] + a1 * D1 + a2 * D2 + (Kp * s1_1 + Ki * Is1_1 + Iks_1) / Kd
        H_1 = X1[10 + i] - Mbar * X1[12 + i]
        tau_1 = Mbar * u_1 + H_1
        assert kmin < khat_1 < kmax  # so the next update uses beta(s2)
        beta = eta * abs(s2_1) if abs(s2_1) >= Phi else -1.0 / (eta * abs(s2_1) + Delta)
        khat_2 = min(max(khat_1 + H * beta, kmin), kmax)

        for out, exp in ((out0, (tau_0, u_0, s1_0, s2_0, khat_0, H_0)),
                         (out1, (tau_1, u_1, s1_1, s2_1, khat_1, H_1))):
            got = [out[2 * m + i] for m in range(6)]
            assert got == pytest.approx(list(exp), rel=1e-11, abs=1e-12)
        assert out2[8 + i] == pytest.approx(khat_2, rel=1e-13)
    # the chosen inputs exercise both signs of e and a non-trivial k_hat
    assert out0[4] * out0[5] != 0.0 and out1[8] > 1.0


def reference_run(p, xs, h):
    """Naive re-implementation of the documented algorithm (full sums over the window)."""
    n_mem = p.memory_length
    hist = {key: ([], []) for key in ("g1", "g2")}
    prev = [dict(y1=0.0, y2=0.0, s1=0.0, Is1=0.0, Iks=0.0, khat=p.k_1_min[i]) for i in range(2)]
    outs = []
    for k, x in enumerate(xs):
        out = [0.0] * 12
        for i in range(2):
            st = prev[i]
            e, de = x[i] - x[6 + i], x[2 + i] - x[8 + i]
            g1, g2 = sig(e, p.c_1[i]), sig(e, p.c_2[i])
            hist["g1"][i].append(g1)
            hist["g2"][i].append(g2)
            ys = []
            for key, al in (("g1", p.b_1[i]), ("g2", p.b_2[i] - 1.0)):
                f = hist[key][i]
                ys.append(h ** -al * sum(gl_w(al, j) * f[k - j] for j in range(min(k, n_mem - 1) + 1)))
            y1, y2 = ys
            D1 = (y1 - st["y1"]) / h if k else 0.0
            D2 = (y2 - st["y2"]) / h if k else 0.0
            s1 = de + p.a_1[i] * y1 + p.a_2[i] * y2
            Is1 = st["Is1"] + h * s1
            ds1 = (s1 - st["s1"]) / h if k else 0.0
            s2 = p.K_p[i] * s1 + p.K_i[i] * Is1 + p.K_d[i] * ds1
            Iks = st["Iks"] + h * (st["khat"] + p.k_bar_1[i]) * sgn(s2)
            u = x[4 + i] + p.a_1[i] * D1 + p.a_2[i] * D2 + (p.K_p[i] * s1 + p.K_i[i] * Is1 + Iks) / p.K_d[i]
            Hh = x[10 + i] - p.M_bar[i] * x[12 + i]
            out[i::2] = [p.M_bar[i] * u + Hh, u, s1, s2, st["khat"], Hh]
            kh = st["khat"]
            if kh == p.k_1_max[i]:
                r = -p.eta[i] * abs(s2)
            elif kh == p.k_1_min[i]:
                r = p.eta[i] * abs(s2)
            elif abs(s2) >= p.Phi[i]:
                r = p.eta[i] * abs(s2)
            else:
                r = -1.0 / (p.eta[i] * abs(s2) + p.Delta[i])
            prev[i] = dict(y1=y1, y2=y2, s1=s1, Is1=Is1, Iks=Iks,
                           khat=min(max(kh + h * r, p.k_1_min[i]), p.k_1_max[i]))
        outs.append(out)
    return outs


def test_matches_reference_with_short_window_and_other_parameters():
    p = dataclasses.replace(PidFontsmParams(), memory_length=17, b_1=(0.3, 0.6), b_2=(0.5, 0.2),
                            c_1=(0.5, 0.9), c_2=(0.7, 0.3), K_i=(2.0, 3.0), k_1_max=(1.5, 3.0), Phi=(5.0, 0.2))
    rng = np.random.default_rng(20)
    xs = [(rng.normal(size=14) * 0.3).tolist() for _ in range(80)]
    ref = reference_run(p, xs, H)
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
    nbytes = (law._gl1.nbytes, law._gl2.nbytes)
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
    assert (law._gl1.nbytes, law._gl2.nbytes) == nbytes


def test_math_modules_do_not_import_fmi_tools():
    root = pathlib.Path(__file__).resolve().parents[2] / "controller_fmu"
    for name in ("fractional.py", "adaptive.py", "pid_fontsm.py"):
        text = (root / name).read_text()
        assert "import fmpy" not in text and "from fmpy" not in text, name
        assert "pythonfmu" not in text, name
