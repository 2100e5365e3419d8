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
h^(-alpha) sum_{j=1}^{N-1} w_j f_{k+1-j} of the next output as one dot product
(the fast form's :func:`.kernels.gl_push`); :meth:`~GrunwaldLetnikov.value` adds the
current sample without changing the state. Storage is fixed at construction
(:func:`gl_storage`, which the PID-FONTSM law also uses for its four channels).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np

from fmu_support.compiled import load

from . import kernels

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


def gl_storage(alphas: Sequence[float], h: float, memory_length: int,
               compiled: bool) -> tuple[tuple[float, ...], tuple[Any, ...]]:
    """(c0, ring): the storage of the windowed operator of orders ``alphas`` (one per channel).

    c0[c] = h^-alpha_c weighs the current sample. ``ring`` holds the pre-scaled past weights
    h^-alpha_c w_j, j = 1..M = N - 1, and the doubled ring buffer of the last M samples, as
    the fast form's push takes them: (weights (M, C), buffer (2 M, C)) for the compiled
    :func:`.kernels.gl_push`, else one (a, b, weights (M,), buffer (2 M, b - a)) per run
    a..b-1 of channels of equal order, for :func:`.kernels.gl_push_numpy`.
    """
    alphas = tuple(float(a) for a in alphas)
    if not alphas:
        raise ValueError("at least one channel is required")
    if not all(math.isfinite(a) for a in alphas):
        raise ValueError(f"alpha = {alphas!r} must be finite")
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0.0):
        raise ValueError(f"h = {h!r} must be finite and > 0")
    if isinstance(memory_length, bool) or not isinstance(memory_length, (int, np.integer)) or memory_length < 1:
        raise ValueError(f"memory_length = {memory_length!r} must be an integer >= 1")
    n = int(memory_length)
    nch = len(alphas)
    c0 = tuple(float(h) ** (-a) for a in alphas)
    if compiled:
        w = np.empty((n - 1, nch))
        for c, a in enumerate(alphas):
            w[:, c] = c0[c] * gl_weights(a, n)[1:]
        return c0, (w, np.zeros((2 * (n - 1), nch)))
    runs = []
    a = 0
    while a < nch:
        b = a + 1
        while b < nch and alphas[b] == alphas[a]:
            b += 1
        runs.append((a, b, c0[a] * gl_weights(alphas[a], n)[1:], np.zeros((2 * (n - 1), b - a))))
        a = b
    return c0, tuple(runs)


def gl_buffers(ring: tuple[Any, ...]) -> list[np.ndarray]:
    """The ring buffers of a :func:`gl_storage` ring, whose columns side by side are the channels."""
    return [ring[1]] if isinstance(ring[0], np.ndarray) else [buf for _, _, _, buf in ring]


def gl_samples(ring: tuple[Any, ...]) -> np.ndarray:
    """A copy of the samples in a :func:`gl_storage` ring, (2 M, C), the same in both forms."""
    return np.hstack(gl_buffers(ring))


def gl_set_samples(ring: tuple[Any, ...], samples: np.ndarray) -> None:
    """Set the samples of a :func:`gl_storage` ring, as :func:`gl_samples` gives them."""
    a = 0
    for buf in gl_buffers(ring):
        buf[...] = samples[:, a:a + buf.shape[1]]
        a += buf.shape[1]


class GrunwaldLetnikov:
    """Windowed Grunwald-Letnikov operator of order alpha on several channels.

    ``alpha`` is a float (same order on every channel; give ``channels``) or a
    sequence with one order per channel. ``h`` is the sample period in s,
    ``memory_length`` the window N in samples (N >= 1; N = 1 keeps only the
    current sample). ``fast`` is the fast form that pushes (:mod:`.kernels`; default:
    the compiled kernels where they load, :func:`fmu_support.compiled.load`).
    """

    __slots__ = ("fast", "_channels", "_c0", "_ring", "_pos", "_past", "_count")

    def __init__(self, alpha: float | Sequence[float], h: float, memory_length: int = DEFAULT_MEMORY_LENGTH,
                 channels: int | None = None, fast: ModuleType | None = None) -> None:
        if isinstance(alpha, (int, float)):
            alphas: tuple[float, ...] = (float(alpha),) * (1 if channels is None else int(channels))
        else:
            alphas = tuple(float(a) for a in alpha)
            if channels is not None and channels != len(alphas):
                raise ValueError(f"channels = {channels!r} does not match {len(alphas)} orders in alpha")
        self.fast = load(kernels) if fast is None else fast
        compiled = self.fast is not kernels
        self._c0, self._ring = gl_storage(alphas, h, memory_length, compiled)
        self._channels = len(alphas)
        self._past: Any = np.zeros(self._channels) if compiled else [0.0] * self._channels
        self.reset()

    @property
    def count(self) -> int:
        """Number of samples pushed since the last reset (k of the next sample)."""
        return self._count

    @property
    def past(self) -> tuple[float, ...]:
        """Cached past parts p_c of the next output (value(c, f) = h^-alpha_c f + p_c)."""
        return tuple(float(v) for v in self._past)

    @property
    def nbytes(self) -> int:
        """Bytes held by the numeric storage (constant over a run)."""
        weights = [self._ring[0]] if isinstance(self._ring[0], np.ndarray) else [w for _, _, w, _ in self._ring]
        past = self._past.nbytes if isinstance(self._past, np.ndarray) else 8 * self._channels
        return sum(a.nbytes for a in weights + gl_buffers(self._ring)) + past

    def reset(self) -> None:
        """Forget all samples (zero history, next sample is t = 0)."""
        for buf in gl_buffers(self._ring):
            buf.fill(0.0)
        self._past[:] = [0.0] * self._channels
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
        if self.fast is kernels:
            self._pos = kernels.gl_push_numpy(self._ring, self._pos, values, self._past)
        else:
            self._pos = self.fast.gl_push(*self._ring, self._pos, np.asarray(values, dtype=np.float64), self._past)
        self._count += 1
