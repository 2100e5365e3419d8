"""Grunwald-Letnikov operator: closed forms, integer orders, order of convergence, memory window."""
from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from scipy.special import gamma

from controller_fmu import kernels
from controller_fmu.fractional import (
    DEFAULT_MEMORY_LENGTH,
    GrunwaldLetnikov,
    gl_buffers,
    gl_weights,
    window_truncation_bound,
)
from tests.oracles.controller_laws import (
    gl_constant,
    gl_direct_sum,
    gl_power_lead,
    gl_weights_binom,
    rl_constant,
    rl_power,
    tail_bound_scipy,
)

ALPHAS = (0.01, 0.5, 0.99, -0.01, -0.5)


def run_gl(alpha, h, samples, memory_length=None):
    """Outputs y_0..y_{n-1} of a one-channel operator on the given samples (value() then push())."""
    op = GrunwaldLetnikov(alpha, h, memory_length or len(samples) + 1)
    out = np.empty(len(samples))
    for k, f in enumerate(samples):
        out[k] = op.value(0, float(f))
        op.push([float(f)])
    return out


def power_error(alpha, p, h, t_end=1.0):
    """Error of the GL value at t_end for f = t^p against Gamma(p+1)/Gamma(p+1-a) t^(p-a) (full memory)."""
    n = int(round(t_end / h))
    t = np.arange(n + 1) * h
    y = run_gl(alpha, h, t ** p)[-1]
    return y - rl_power(alpha, p, t_end)


def test_weights_are_signed_binomials():
    for a in ALPHAS + (1.3, -1.7, 2.0):
        np.testing.assert_allclose(gl_weights(a, 12), gl_weights_binom(a, 12), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("p", [1, 2])
@pytest.mark.parametrize("alpha", ALPHAS)
def test_power_closed_form(alpha, p):
    # The scheme is first order: y = D^a f - (a h / 2) D^(a+1) f + O(h^2) (module docstring), and for
    # f = t^p the first-order term is -(a h/2) Gamma(p+1)/Gamma(p-a) t^(p-a-1). Tolerance: that term
    # with a 20 % margin plus 5 h^2 for the O(h^2) remainder (it is < 1e-6 here).
    h = 1e-3
    err = power_error(alpha, p, h)
    lead = gl_power_lead(alpha, p, h)
    assert abs(err) <= 1.2 * abs(lead) + 5 * h ** 2, (err, lead)
    # and the error is that first-order term, up to O(h^2)
    assert abs(err - lead) <= 5 * h ** 2, (err, lead)
    # absolute accuracy at t = 1 s, h = 1 ms: below 1e-3 for every case
    assert abs(err) < 1.0e-3


@pytest.mark.parametrize("p", [1, 2])
@pytest.mark.parametrize("alpha", ALPHAS)
def test_observed_order_is_one(alpha, p):
    e1 = power_error(alpha, p, 2e-3)
    e2 = power_error(alpha, p, 1e-3)
    order = math.log2(abs(e1 / e2))
    assert 0.95 < order < 1.05, order


@pytest.mark.parametrize("alpha", ALPHAS)
def test_constant_closed_form(alpha):
    # D^a 1 = t^-a / Gamma(1-a) (Riemann-Liouville, terminal 0). The GL value is exactly
    # h^-a Gamma(k+1-a) / (Gamma(1-a) k!), whose relative error is -a(1-a) h / (2 t) + O(h^2/t^2).
    h, t_end = 1e-3, 0.5
    n = int(round(t_end / h))
    y = run_gl(alpha, h, np.ones(n + 1))
    exact = rl_constant(alpha, t_end)
    rel = y[-1] / exact - 1.0
    lead = -alpha * (1 - alpha) * h / (2 * t_end)
    assert abs(rel) <= 1.2 * abs(lead) + 10 * (h / t_end) ** 2, (rel, lead)
    # the exact finite-sum identity (partial sums of the weights)
    k = np.arange(1, n + 1)
    ref = gl_constant(alpha, h, k)
    # (rounding: the sum cancels strongly for alpha near 1, hence 1e-9)
    np.testing.assert_allclose(y[1:], ref, rtol=1e-9)


def test_integer_orders_exact():
    rng = np.random.default_rng(1)
    h = 1e-3
    f = rng.normal(size=400)
    # order 0: identity, bit for bit
    assert np.array_equal(run_gl(0.0, h, f, memory_length=50), f)
    # order 1: backward difference, f_{-1} = 0 (rounding only; window irrelevant since w_j = 0, j >= 2)
    d = np.diff(np.concatenate(([0.0], f))) / h
    np.testing.assert_allclose(run_gl(1.0, h, f, memory_length=3), d, rtol=1e-12, atol=1e-12 * np.abs(d).max())
    # order -1: rectangle sum h * sum_{j<=k} f_j while k < N
    s = h * np.cumsum(f)
    np.testing.assert_allclose(run_gl(-1.0, h, f, memory_length=len(f)), s, rtol=0, atol=1e-13)
    # with a window of N samples it is the moving sum of the last N samples
    n = 25
    moving = h * np.array([f[max(0, k - n + 1):k + 1].sum() for k in range(len(f))])
    np.testing.assert_allclose(run_gl(-1.0, h, f, memory_length=n), moving, rtol=0, atol=1e-13)


def test_direct_sum_definition_with_window():
    # y_k = h^-a sum_{j=0}^{min(k, N-1)} w_j f_{k-j}, computed naively, for several alphas incl. > 1
    rng = np.random.default_rng(2)
    h, n_mem = 2e-3, 37
    f = rng.uniform(-1, 1, size=300)
    for a in ALPHAS + (1.5, -1.3):
        ref = gl_direct_sum(gl_weights(a, n_mem), f, h, a, n_mem)
        np.testing.assert_allclose(run_gl(a, h, f, memory_length=n_mem), ref, rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_memory_window_truncation_within_bound(alpha):
    h, n_mem, n = 1e-3, 200, 3000
    t = np.arange(n) * h
    f = 0.7 * np.sin(3.0 * t) + 0.3 * np.cos(11.0 * t) + 0.2
    full = run_gl(alpha, h, f, memory_length=n + 1)
    win = run_gl(alpha, h, f, memory_length=n_mem)
    diff = np.abs(full - win)
    # inside the window the results agree (up to the summation order of the two dot products)
    assert np.all(diff[:n_mem] <= 1e-13 * (1.0 + np.abs(full[:n_mem])))
    for k in range(n_mem, n, 97):
        f_max = np.abs(f[:k - n_mem + 1]).max()
        bound = window_truncation_bound(alpha, h, n_mem, k, f_max)
        assert bound == pytest.approx(tail_bound_scipy(alpha, h, n_mem, k, f_max), rel=1e-9)
        # and the tail sum equals the explicit sum of |w_j|, j = N..k
        explicit = h ** -alpha * f_max * np.abs(gl_weights(alpha, k + 1)[n_mem:]).sum()
        assert bound == pytest.approx(explicit, rel=1e-9)
        assert diff[k] <= bound * (1 + 1e-9) + 1e-12
    # a constant positive input attains the bound (all w_j, j >= 1, have one sign for |alpha| < 1)
    k = n - 1
    c_full = run_gl(alpha, h, np.ones(n), memory_length=n + 1)[k]
    c_win = run_gl(alpha, h, np.ones(n), memory_length=n_mem)[k]
    assert abs(c_full - c_win) == pytest.approx(window_truncation_bound(alpha, h, n_mem, k), rel=1e-8)


def test_truncation_bound_asymptotic_forms():
    # h^-a |P_k - P_{N-1}| ~= |t_k^-a - L^-a| / Gamma(1-a), L = N h (module docstring)
    h, n_mem = 1e-3, 1000
    big_l = n_mem * h
    for a in ALPHAS:
        for k in (5000, 20000, 10 ** 6):
            t = k * h
            b = window_truncation_bound(a, h, n_mem, k)
            assert b == pytest.approx(abs(t ** -a - big_l ** -a) / gamma(1 - a), rel=2e-3)
            if a > 0:  # fading memory: uniformly below L^-a / Gamma(1-a) (Podlubny)
                assert b <= big_l ** -a / gamma(1 - a)
    # a fast-fading order approaches the uniform bound, a slow one (0.01) stays well below it
    assert window_truncation_bound(0.99, h, n_mem, 10 ** 6) == pytest.approx(big_l ** -0.99 / gamma(0.01), rel=1e-2)
    assert window_truncation_bound(0.01, h, n_mem, 20000) == pytest.approx(0.0295, abs=5e-4)
    # the fractional integral's bound grows with t: 0.030 max|f| at t = 20 s for b2 - 1 = -0.01
    assert window_truncation_bound(-0.01, h, n_mem, 20000) == pytest.approx(0.030, abs=1e-3)
    assert window_truncation_bound(-0.01, h, n_mem, 10 ** 6) > window_truncation_bound(-0.01, h, n_mem, 20000)


def test_value_does_not_change_state():
    rng = np.random.default_rng(3)
    a = GrunwaldLetnikov((0.3, -0.4), 1e-3, 50)
    b = GrunwaldLetnikov((0.3, -0.4), 1e-3, 50)
    for _ in range(120):
        f = rng.normal(size=2).tolist()
        for _ in range(3):
            a.value(0, rng.normal())
            a.value(1, rng.normal())
            a.values(rng.normal(size=2).tolist())
        assert a.values(f) == b.values(f)
        assert a.past == b.past
        a.push(f)
        b.push(f)
    assert a.count == b.count == 120


def test_channels_match_single_channel_operators():
    rng = np.random.default_rng(4)
    alphas = (0.01, -0.01, 0.5)
    h, n_mem = 1e-3, 64
    multi = GrunwaldLetnikov(alphas, h, n_mem)
    uniform = GrunwaldLetnikov(0.5, h, n_mem, channels=3)
    singles = [GrunwaldLetnikov(a, h, n_mem) for a in alphas]
    single_u = GrunwaldLetnikov(0.5, h, n_mem)
    for _ in range(300):
        f = rng.normal(size=3).tolist()
        for c, s in enumerate(singles):
            assert multi.value(c, f[c]) == pytest.approx(s.value(0, f[c]), rel=1e-12, abs=1e-14)
        for c in range(3):
            assert uniform.value(c, f[0]) == pytest.approx(single_u.value(0, f[0]), rel=1e-12, abs=1e-14)
        multi.push(f)
        uniform.push([f[0]] * 3)
        single_u.push([f[0]])
        for c, s in enumerate(singles):
            s.push([f[c]])


def test_memory_length_one_keeps_only_current_sample():
    op = GrunwaldLetnikov(0.5, 1e-2, 1)
    op.push([3.0])
    assert op.value(0, 2.0) == pytest.approx(1e-2 ** -0.5 * 2.0)


@pytest.mark.parametrize("form", ["python", "compiled"])
def test_storage_constant_over_long_run(form, request):
    fast = kernels if form == "python" else request.getfixturevalue("fast")
    op = GrunwaldLetnikov(0.01, 1e-3, DEFAULT_MEMORY_LENGTH, channels=2, fast=fast)
    nbytes0 = op.nbytes
    buffers0 = gl_buffers(op._ring)
    weights = 999 if form == "python" else 999 * 2  # one weight vector per run of equal orders, else per channel
    assert nbytes0 == (2 * 999 * 2 + weights + 2) * 8
    rng = np.random.default_rng(5)
    vals = rng.normal(size=(30000, 2)).tolist()
    for v in vals[:5000]:
        op.push(v)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for v in vals[5000:]:
            op.push(v)
            op.value(0, 1.0)
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert after - before < 4096, after - before
    assert op.nbytes == nbytes0 and all(a is b for a, b in zip(gl_buffers(op._ring), buffers0))
    assert op.count == 30000


@pytest.mark.parametrize("kwargs", [dict(alpha=0.5, h=0.0), dict(alpha=0.5, h=1e-3, memory_length=0),
                                    dict(alpha=float("nan"), h=1e-3), dict(alpha=(0.1, 0.2), h=1e-3, channels=3),
                                    dict(alpha=0.5, h=1e-3, memory_length=10.0)])
def test_invalid_construction(kwargs):
    with pytest.raises(ValueError):
        GrunwaldLetnikov(**kwargs)
