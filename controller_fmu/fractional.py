"""Grunwald-Letnikov fractional operator with a fixed memory window (FMI-free).

For samples f_k = f(t_k), t_k = k h, lower terminal 0 and zero history
(f_j = 0 for j < 0), the operator of order ``alpha`` (any real) is::

    y_k = h^(-alpha) sum_{j=0}^{min(k, N-1)} w_j f_{k-j}
    w_0 = 1,  w_j = w_{j-1} (1 - (alpha + 1) / j) = (-1)^j binom(alpha, j)

with a window of N = ``memory_length`` samples (short-memory principle). It is
the identity for alpha = 0, the backward difference for alpha = 1, the
rectangle sum for alpha = -1 (while k < N), and a Riemann-Liouville fractional
derivative (0 < alpha < 1) or integral (-1 < alpha < 0) otherwise. For smooth f
and full memory it is first order in h::

    y_k = D^alpha f(t_k) - (alpha h / 2) D^(alpha+1) f(t_k) + O(h^2)

Window truncation: for |f| <= f_max the windowed and full-memory values differ
by at most h^(-alpha) f_max sum_{j=N}^{k} |w_j|. For -1 < alpha < 1 the w_j
(j >= 1) share one sign and the sum is |P_k - P_{N-1}| with the partial sums
P_n = Gamma(n+1-alpha) / (Gamma(1-alpha) Gamma(n+1)), about
|t_k^(-alpha) - (N h)^(-alpha)| / Gamma(1-alpha): bounded in time for a
derivative, growing with t for an integral (:func:`window_truncation_bound`).

:class:`GrunwaldLetnikov` serves several channels (e.g. the two joints) and fits
the evaluate/commit contract of :mod:`.base`: :meth:`~GrunwaldLetnikov.push`
stores the samples in a doubled ring buffer and precomputes the past part
h^(-alpha) sum_{j=1}^{N-1} w_j f_{k+1-j} of the next output as one dot product;
:meth:`~GrunwaldLetnikov.value` adds the current sample without changing the
state. Storage is fixed at construction.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: default memory window in samples (1 s at h = 1 ms)
DEFAULT_MEMORY_LENGTH = 1000


def gl_weights(alpha: float, n: int) -> np.ndarray:
    """The first ``n`` Grunwald-Letnikov weights w_0..w_{n-1} of order ``alpha``."""
    if n < 1:
        raise ValueError(f"n = {n!r} must be >= 1")
    w = np.empty(n)
    w[0] = 1.0
    if n > 1:
        j = np.arange(1, n, dtype=float)
        np.cumprod(1.0 - (alpha + 1.0) / j, out=w[1:])
    return w


def _partial_sum(alpha: float, n: int) -> float:
    """P_n = sum_{j=0}^{n} w_j(alpha) = Gamma(n+1-alpha) / (Gamma(1-alpha) Gamma(n+1)), alpha < 1."""
    return math.exp(math.lgamma(n + 1.0 - alpha) - math.lgamma(1.0 - alpha) - math.lgamma(n + 1.0))


def window_truncation_bound(alpha: float, h: float, memory_length: int, k: int, f_max: float = 1.0) -> float:
    """Bound on |full-memory y_k - windowed y_k| for |f| <= f_max: h^-alpha f_max sum_{j=N}^{k} |w_j|."""
    n = int(memory_length)
    if k < n or alpha == 0.0:
        return 0.0
    if -1.0 < alpha < 1.0:
        tail = abs(_partial_sum(alpha, k) - _partial_sum(alpha, n - 1))
    else:
        tail = float(np.abs(gl_weights(alpha, k + 1)[n:]).sum())
    return h ** (-alpha) * f_max * tail


class GrunwaldLetnikov:
    """Windowed Grunwald-Letnikov operator of order alpha on several channels.

    ``alpha`` is a float (same order on every channel; give ``channels``) or a
    sequence with one order per channel. ``h`` is the sample period in s,
    ``memory_length`` the window N in samples (N >= 1; N = 1 keeps only the
    current sample).
    """

    __slots__ = ("_m", "_channels", "_c0", "_w", "_uniform", "_buf", "_pos", "_past_arr", "_past", "_count")

    def __init__(self, alpha: float | Sequence[float], h: float, memory_length: int = DEFAULT_MEMORY_LENGTH,
                 channels: int | None = None) -> None:
        if isinstance(alpha, (int, float)):
            nch = 1 if channels is None else int(channels)
            alphas = (float(alpha),) * nch
        else:
            alphas = tuple(float(a) for a in alpha)
            nch = len(alphas)
            if channels is not None and channels != nch:
                raise ValueError(f"channels = {channels!r} does not match {nch} orders in alpha")
        if nch < 1:
            raise ValueError("at least one channel is required")
        if not all(math.isfinite(a) for a in alphas):
            raise ValueError(f"alpha = {alphas!r} must be finite")
        if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0.0):
            raise ValueError(f"h = {h!r} must be finite and > 0")
        if isinstance(memory_length, bool) or not isinstance(memory_length, (int, np.integer)) or memory_length < 1:
            raise ValueError(f"memory_length = {memory_length!r} must be an integer >= 1")
        n = int(memory_length)
        m = self._m = n - 1  # samples kept for the past part
        self._channels = nch
        self._c0 = [float(h) ** (-a) for a in alphas]
        self._uniform = len(set(alphas)) == 1
        if self._uniform:
            # pre-scaled past weights h^-alpha w_1..w_{N-1}, shape (M,)
            self._w = self._c0[0] * gl_weights(alphas[0], n)[1:]
        else:
            # one column per channel, shape (M, C)
            self._w = np.empty((m, nch))
            for c, a in enumerate(alphas):
                self._w[:, c] = self._c0[c] * gl_weights(a, n)[1:]
        self._buf = np.zeros((2 * m, nch))  # doubled ring buffer, rows = samples
        self._past_arr = np.zeros(nch)
        self.reset()

    @property
    def count(self) -> int:
        """Number of samples pushed since the last reset (k of the next sample)."""
        return self._count

    @property
    def past(self) -> tuple[float, ...]:
        """Cached past parts p_c of the next output (value(c, f) = h^-alpha_c f + p_c)."""
        return tuple(self._past)

    @property
    def nbytes(self) -> int:
        """Bytes held by the numeric storage (constant over a run)."""
        return self._buf.nbytes + self._w.nbytes + self._past_arr.nbytes

    def reset(self) -> None:
        """Forget all samples (zero history, next sample is t = 0)."""
        self._buf.fill(0.0)
        self._past_arr.fill(0.0)
        self._past = [0.0] * self._channels
        self._pos = 0
        self._count = 0

    def value(self, channel: int, f_new: float) -> float:
        """Output at the current sample of ``channel`` if its current input is ``f_new`` (no state change)."""
        return self._c0[channel] * f_new + self._past[channel]

    def values(self, f_new: Sequence[float]) -> list[float]:
        """value() of every channel (no state change)."""
        c0 = self._c0
        past = self._past
        return [c0[c] * f_new[c] + past[c] for c in range(self._channels)]

    def push(self, values: Sequence[float]) -> None:
        """Append the current samples (one per channel) and precompute the past part of the next output."""
        self._count += 1
        m = self._m
        if m == 0:
            return
        pos = self._pos - 1 if self._pos > 0 else m - 1
        buf = self._buf
        buf[pos:pos + 2 * m:m] = values  # rows pos and pos + m (the doubled copy)
        self._pos = pos
        window = buf[pos:pos + m]
        if self._uniform:
            np.dot(self._w, window, out=self._past_arr)
        else:
            _rowdot(window, self._w, self._past_arr)
        self._past = self._past_arr.tolist()


if hasattr(np, "vecdot"):
    def _rowdot(window: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
        np.vecdot(window, w, axis=0, out=out)  # type: ignore[call-overload]  # the stubs lack the gufunc's axis
else:  # numpy < 2.0
    def _rowdot(window: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
        np.einsum("ij,ij->j", window, w, out=out)
