"""Grunwald-Letnikov fractional operator with a fixed memory window (FMI-free).

Scheme
------
For a sampled signal f_k = f(t_k), t_k = k h, lower terminal t = 0 and zero
history before the first sample (f_j = 0 for j < 0), the operator of order
``alpha`` is

    y_k = h^(-alpha) * sum_{j=0}^{min(k, N-1)} w_j f_{k-j},
    w_0 = 1,  w_j = w_{j-1} (1 - (alpha + 1) / j)      (w_j = (-1)^j binom(alpha, j)),

with N = ``memory_length`` samples (the short-memory principle: only the last
N samples, a window of length L = N h, are kept). ``alpha`` may be any real:

- alpha = 0: w = (1, 0, 0, ...), the identity (exact);
- alpha = 1: w = (1, -1, 0, ...), the backward difference (f_k - f_{k-1}) / h;
- alpha = -1: w_j = 1, the rectangle sum h * sum_{j<=k} f_j (exact while k < N);
- alpha in (0, 1): a fractional derivative (Riemann-Liouville, terminal 0);
- alpha in (-1, 0): a fractional integral (Riemann-Liouville, terminal 0).

Order
-----
For f smooth on [0, t] and full memory, y_k approximates the Riemann-Liouville
operator D^alpha f(t_k) to first order in h: the generating function
((1 - exp(-z h)) / h)^alpha = z^alpha (1 - alpha z h / 2 + O(h^2)) gives

    y_k = D^alpha f(t_k) - (alpha h / 2) D^(alpha+1) f(t_k) + O(h^2)

at a fixed t_k > 0. For f = t^p this is -(alpha h/2) Gamma(p+1)/Gamma(p-alpha)
t^(p-alpha-1). For a constant (a jump at t = 0 from the zero history) the GL
value is exactly h^-alpha Gamma(k+1-alpha)/(Gamma(1-alpha) k!), with relative
error -alpha (1-alpha) h / (2 t) + O((h/t)^2). Functions that are only Hoelder
at some point (e.g. sig(e)^c with c < 1 at a zero crossing of e) converge more
slowly near that point. Measured errors (GL minus closed form) at t = 1 s,
h = 1 ms, full memory (tests/controller/test_fractional.py):

    alpha        0.01      0.5       0.99      -0.01     -0.5
    f = t      -4.97e-6  -1.41e-4  -4.98e-6   5.03e-6   2.82e-4
    f = t^2    -1.00e-5  -5.64e-4  -9.96e-4   9.96e-6   3.76e-4
    f = 1      -4.92e-6  -7.05e-5  -4.98e-8   5.08e-6   4.23e-4

Each matches the first-order term above to O(h^2), and halving h halves the
error (observed order 1.000 in every case).

Memory-window truncation
------------------------
The truncated and the full-memory results differ by
h^(-alpha) sum_{j=N}^{k} w_j f_{k-j}, so

    |y_k^full - y_k^N| <= h^(-alpha) max_{0<=i<=k-N} |f_i| * T,
    T = sum_{j=N}^{k} |w_j|.

For alpha in (-1, 1) all w_j (j >= 1) have one sign (negative for alpha in
(0, 1), positive for alpha in (-1, 0)), and the partial sums of w are the
weights of order alpha - 1:  sum_{j=0}^{n} w_j = P_n,
P_n = Gamma(n + 1 - alpha) / (Gamma(1 - alpha) Gamma(n + 1)) ~ n^(-alpha) /
Gamma(1 - alpha). Hence T = |P_k - P_{N-1}| exactly (attained by a constant
input), and with L = N h, t_k = k h:

    |error| <= max|f| * h^(-alpha) |P_k - P_{N-1}|
            ~= max|f| * |t_k^(-alpha) - L^(-alpha)| / Gamma(1 - alpha).

- alpha in (0, 1) (fading memory): the bound increases to
  max|f| h^(-alpha) P_{N-1} ~= max|f| L^(-alpha) / Gamma(1 - alpha) as t grows,
  uniformly in time (Podlubny's short-memory bound). A small alpha forgets
  very slowly: for alpha = 0.01, L = 1 s the bound is 0.0295 max|f| at t = 20 s
  (relative to the value itself for a constant f: (t/L)^alpha - 1, 2.3 % at
  t = 10 s) and tends to 0.99 max|f| only as t -> infinity.
- alpha in (-1, 0) (fractional integral, non-fading memory): the bound
  max|f| (t_k^|alpha| - L^|alpha|) / Gamma(1 + |alpha|) grows without bound in
  t (slowly: for alpha = -0.01, L = 1 s, t = 20 s it is 0.030 max|f|).

:func:`window_truncation_bound` evaluates h^(-alpha) max|f| T (with the closed
form for alpha in (-1, 1), the explicit sum otherwise).

Implementation and cost
-----------------------
The operator serves several channels at once (e.g. the two joints), each with
its own alpha. It fits the evaluate/commit contract of :mod:`.base`:

- :meth:`GrunwaldLetnikov.push` appends the current samples of all channels to
  a doubled ring buffer (each sample is written at ``pos`` and ``pos + N - 1``,
  so the last N - 1 samples, newest first, are always the contiguous slice
  ``buf[pos:pos + N - 1]``) and computes, once, the past part of the next
  output  p_c = h^(-alpha_c) sum_{j=1}^{N-1} w_j f_{k+1-j}  as one dot product
  with the precomputed, pre-scaled weights (one ``numpy.dot`` when all channels
  share alpha, one ``numpy.vecdot`` otherwise). The zero history needs no
  special case: the buffer starts zeroed.
- :meth:`GrunwaldLetnikov.value` returns h^(-alpha_c) f_new + p_c: O(1), two
  float operations, no state change; it can be called any number of times.

Storage is fixed at construction (2 (N - 1) x channels doubles for the buffer,
N - 1 pre-scaled weights, per channel when the orders differ); nothing grows
with run time, and a push allocates nothing but the small list of cached past
parts (one float per channel).

Measured cost per push, default memory_length = 1000, 2 channels with equal
alpha, measured on a 2-core machine: 1.6 us (about 0.9 us of it the dot
product, 0.4 us the two buffer writes); 2 channels with different alpha:
2.4 us; value(): 0.07 us.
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
    current sample). See the module docstring for the scheme and its accuracy.
    """

    __slots__ = ("_alpha", "_h", "_n", "_m", "_channels", "_c0", "_w", "_uniform", "_buf", "_pos",
                 "_past_arr", "_past", "_count")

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
        self._alpha = alphas
        self._h = float(h)
        self._n = int(memory_length)
        self._m = self._n - 1  # samples kept for the past part
        self._channels = nch
        self._c0 = [self._h ** (-a) for a in alphas]
        self._uniform = len(set(alphas)) == 1
        m = self._m
        if self._uniform:
            # pre-scaled past weights h^-alpha w_1..w_{N-1}, shape (M,)
            self._w = self._c0[0] * gl_weights(alphas[0], self._n)[1:]
        else:
            # one column per channel, shape (M, C)
            self._w = np.empty((m, nch))
            for c, a in enumerate(alphas):
                self._w[:, c] = self._c0[c] * gl_weights(a, self._n)[1:]
        self._buf = np.zeros((2 * m, nch))  # doubled ring buffer, rows = samples
        self._past_arr = np.zeros(nch)
        self.reset()

    # -- properties -------------------------------------------------------
    @property
    def alpha(self) -> tuple[float, ...]:
        return self._alpha

    @property
    def h(self) -> float:
        return self._h

    @property
    def memory_length(self) -> int:
        return self._n

    @property
    def channels(self) -> int:
        return self._channels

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

    # -- operation --------------------------------------------------------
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
        np.vecdot(window, w, axis=0, out=out)
else:  # numpy < 2.0
    def _rowdot(window: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
        np.einsum("ij,ij->j", window, w, out=out)
