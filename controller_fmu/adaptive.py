"""Adaptive law of eq. (12) for the reaching gain k_hat_1 (FMI-free).

Eq. (12) gives the rate of k_hat_1 (ambiguity: it prints ``k_hat_1i = {...}``;
the text and the Lyapunov analysis, eqs. (24)-(27), use d/dt k_hat_1i)::

    d/dt k_hat = -eta |s2|   if k_hat = k_max
               = beta(s2)    if k_min < k_hat < k_max
               =  eta |s2|   if k_hat = k_min

    beta(s2) = eta |s2| if |s2| >= Phi, else -1 / (eta |s2| + Delta)

with 0 < k_min < k_max and k_hat(0) = k_min (Table 1). One sample of period h
is a forward-Euler step clipped to the bounds, so that they are hit exactly and
the cases compare by equality as printed::

    k_hat_{k+1} = min(max(k_hat_k + h rate(k_hat_k, s2_k), k_min), k_max)

The law is kept as printed: at k_max the rate is -eta |s2| whatever |s2|, and
-1 / (eta |s2| + Delta) is evaluated in SI units although its unit is the
inverse of that of eta |s2|.

The two functions are the fast form's (:mod:`.kernels`), which the compiled law runs too.
"""
from __future__ import annotations

from .kernels import adaptive_rate, adaptive_update

__all__ = ["adaptive_rate", "adaptive_update"]
