"""The adaptive law of eq. (12) for the reaching gain k_hat_1 (FMI-free).

Eq. (12) prints ``k_hat_1i = {...}``, but the text (``k_hat_1i will increase
when ...``) and the Lyapunov analysis (eqs. 24-27 use d/dt k_hat_1i in each
case) show that it gives the *rate* d/dt k_hat_1i (design notes, ambiguity 2):

    d/dt k_hat = -eta |s2|      if k_hat = k_max
               = beta(s2)       if k_min < k_hat < k_max
               =  eta |s2|      if k_hat = k_min

    beta(s2) =  eta |s2|                    if |s2| >= Phi
             = -1 / (eta |s2| + Delta)      if |s2| <  Phi

with 0 < k_min < k_max, eta, Phi, Delta > 0 and k_hat(0) = k_min (Table 1).

Discretisation (sample period h): the rate at t_k uses k_hat_k and s2_k, and
one forward-Euler step integrates it over [t_k, t_k + h], clipped to the bounds:

    k_hat_{k+1} = min(max(k_hat_k + h * rate(k_hat_k, s2_k), k_min), k_max).

Clipping makes the bounds be hit exactly (so the three cases, which compare
k_hat with the bounds by equality, are taken as the paper means them), and
keeps k_hat in [k_min, k_max] for any s2 sequence. Values outside the bounds
(never produced by :func:`adaptive_update`) are treated as lying at the
nearest bound.

Notes on the law as printed (kept as the paper states it):

- At k_max the rate is -eta|s2| whatever |s2|, so k_hat leaves k_max and, if
  |s2| >= Phi, climbs back: in discrete time it alternates between k_max and
  about k_max - h eta |s2| while |s2| stays large.
- At k_min the rate is +eta|s2| >= 0 even if |s2| < Phi; one step later the
  middle case gives -1/(eta|s2| + Delta) (down to -1/Delta = -25 with Table 1)
  and the clip returns k_hat to k_min: a ripple of at most h eta Phi (1e-4 with
  Table 1 and h = 1 ms) above k_min.
- -1/(eta|s2| + Delta) is not dimensionally consistent with eta|s2| (it has
  the inverse unit); it is evaluated numerically in SI units, as the paper does.
"""
from __future__ import annotations


def adaptive_rate(k_hat: float, s2: float, eta: float, Phi: float, Delta: float,
                  k_min: float, k_max: float) -> float:
    """d/dt k_hat of eq. (12) at the current (k_hat, s2)."""
    a = abs(s2)
    if k_hat >= k_max:
        return -eta * a
    if k_hat <= k_min:
        return eta * a
    if a >= Phi:
        return eta * a
    return -1.0 / (eta * a + Delta)


def adaptive_update(k_hat: float, s2: float, eta: float, Phi: float, Delta: float,
                    k_min: float, k_max: float, h: float) -> float:
    """k_hat one sample later: forward Euler of eq. (12) over [t_k, t_k + h], clipped to [k_min, k_max]."""
    a = abs(s2)
    if k_hat >= k_max:
        rate = -eta * a
    elif k_hat <= k_min:
        rate = eta * a
    elif a >= Phi:
        rate = eta * a
    else:
        rate = -1.0 / (eta * a + Delta)
    k = k_hat + h * rate
    if k >= k_max:
        return k_max
    if k <= k_min:
        return k_min
    return k
