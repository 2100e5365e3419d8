"""Adaptive law of eq. (12): the three cases, beta(s2), the bounds and the forward-Euler update."""
from __future__ import annotations

import numpy as np
import pytest

from controller_fmu.adaptive import adaptive_rate, adaptive_update

# Table 1 values
ETA, PHI, DELTA, KMIN, KMAX, H = 1.0, 0.1, 0.04, 1.0, 10.0, 1e-3
LAW = dict(eta=ETA, Phi=PHI, Delta=DELTA, k_min=KMIN, k_max=KMAX)


def rate(k_hat, s2):
    return adaptive_rate(k_hat, s2, **LAW)


def update(k_hat, s2, h=H):
    return adaptive_update(k_hat, s2, **LAW, h=h)


@pytest.mark.parametrize("s2", [0.0, 0.05, -0.05, 0.1, -3.0, 250.0])
def test_case_at_k_max(s2):
    assert rate(KMAX, s2) == -ETA * abs(s2)
    assert rate(KMAX, s2) <= 0.0


@pytest.mark.parametrize("s2", [0.0, 0.05, -0.05, 0.1, -3.0, 250.0])
def test_case_at_k_min(s2):
    assert rate(KMIN, s2) == ETA * abs(s2)
    assert rate(KMIN, s2) >= 0.0


@pytest.mark.parametrize("k_hat", [KMIN + 1e-12, 3.0, KMAX - 1e-12])
def test_case_between_bounds(k_hat):
    # beta(s2) = eta |s2| for |s2| >= Phi (including |s2| = Phi) ...
    for s2 in (PHI, -PHI, 0.5, -7.0):
        assert rate(k_hat, s2) == ETA * abs(s2) > 0.0
    # ... and -1 / (eta |s2| + Delta) for |s2| < Phi
    for s2 in (0.0, 0.03, -0.03, 0.0999):
        assert rate(k_hat, s2) == -1.0 / (ETA * abs(s2) + DELTA) < 0.0
    assert rate(k_hat, 0.0) == -1.0 / DELTA == -25.0
    # the decrease rate is bounded by 1 / Delta and at least 1 / (eta Phi + Delta)
    for s2 in np.linspace(-0.0999, 0.0999, 41):
        assert -1.0 / DELTA <= rate(k_hat, s2) <= -1.0 / (ETA * PHI + DELTA)


def test_other_parameters():
    law = dict(eta=2.5, Phi=0.3, Delta=0.2, k_min=0.5, k_max=4.0)
    assert adaptive_rate(2.0, 0.2, **law) == -1.0 / (2.5 * 0.2 + 0.2)
    assert adaptive_rate(2.0, -0.3, **law) == 2.5 * 0.3
    assert adaptive_rate(4.0, 1.0, **law) == -2.5
    assert adaptive_rate(0.5, -0.1, **law) == 2.5 * 0.1 * 1.0
    assert adaptive_update(2.0, 1.0, **law, h=0.01) == pytest.approx(2.0 + 0.01 * 2.5)


def test_update_is_clipped_forward_euler():
    rng = np.random.default_rng(10)
    for _ in range(2000):
        k = float(rng.choice([KMIN, KMAX, rng.uniform(KMIN, KMAX)]))
        s2 = float(rng.normal() * rng.choice([0.01, 0.1, 1.0, 100.0]))
        h = float(rng.choice([1e-4, 1e-3, 1e-2]))
        expected = min(max(k + h * rate(k, s2), KMIN), KMAX)
        assert update(k, s2, h) == expected


def test_bounds_are_hit_exactly():
    # from just above k_min with small |s2|: decreases by about h * 25 and lands exactly on k_min
    assert update(KMIN + 1e-3, 0.01) == KMIN
    # from just below k_max with large |s2|: lands exactly on k_max
    assert update(KMAX - 1e-3, 50.0) == KMAX
    # starting at k_hat(0) = k_min (Table 1), a large s2 raises k_hat by h eta |s2| ...
    assert update(KMIN, 2.0) == KMIN + H * ETA * 2.0
    # ... and s2 = 0 keeps it there (rate eta |s2| = 0)
    assert update(KMIN, 0.0) == KMIN
    # at k_max the rate is -eta |s2|: k_hat leaves k_max even for large |s2| (eq. 12 as printed)
    assert update(KMAX, 2.0) == KMAX - H * ETA * 2.0
    assert update(KMAX, 0.0) == KMAX
    # a huge step is clipped, never overshoots
    assert update(5.0, 1e9) == KMAX
    assert update(5.0, 0.0, h=10.0) == KMIN


def test_random_s2_sequences_stay_in_bounds_and_reach_them():
    rng = np.random.default_rng(11)
    hit_min = hit_max = 0
    for trial in range(40):
        scale = [0.02, 0.2, 5.0, 500.0][trial % 4]
        k = KMIN
        prev = k
        for s2 in (rng.normal(size=3000) * scale).tolist():
            r = rate(k, s2)
            k_new = update(k, s2)
            assert KMIN <= k_new <= KMAX
            # the change has the sign of the rate (or is 0 at a bound)
            if r > 0:
                assert k_new >= k
            elif r < 0:
                assert k_new <= k
            else:
                assert k_new == k
            hit_min += k_new == KMIN
            hit_max += k_new == KMAX
            prev, k = k, k_new
        assert KMIN <= prev <= KMAX
    assert hit_min > 0 and hit_max > 0


def test_small_s2_drives_gain_down_large_s2_up():
    k = KMIN
    for _ in range(2000):  # |s2| >= Phi: grows like eta |s2| t
        k = update(k, 1.0)
    assert k == pytest.approx(KMIN + 2000 * H * ETA * 1.0)
    for _ in range(1000):  # |s2| < Phi: falls at 1/(eta|s2| + Delta) = 20 per second, then rests at k_min
        k = update(k, 0.01)
    assert k == KMIN
    # the ripple at k_min under small |s2| is at most h eta Phi
    ks = []
    for _ in range(100):
        k = update(k, 0.09)
        ks.append(k)
    assert max(ks) - KMIN <= H * ETA * PHI + 1e-15
