"""The delayed-signal buffer of time-delay estimation (TDE), held by the master (FMI-free).

TDE (paper eq. 15) needs tau(t - L) and the link acceleration at t - L, with
L = n_L h (n_L >= 1 communication steps). The master provides both so that the
controller FMUs stay pure functions of their inputs and can be used in other
FMI tools. The semantics, at communication point t_k:

- ``tau_delayed`` = the torque *applied to the plant* over [t_{k-n}, t_{k-n+1}]
  (with Gauss-Seidel coupling this is the controller's tau_{k-n}; with Jacobi,
  the value the plant actually received on that interval);
- ``ddq_delayed`` = (dq(t_{k-n+1}) - dq(t_{k-n})) / h: the backward difference
  of the *measured* link velocity over the same interval, i.e. the mean
  acceleration that the torque above produced. For n = 1 both belong to the
  last completed step.

Before the first samples exist (k - n < 0) the history is taken as the
initial condition at rest in the TDE sense: tau = 0 and dq = dq(t_0), so both
delayed signals are 0 (H_hat starts at 0). The plant's exact acceleration
output is never used here: it is for diagnostics only.

Storage is a ring of n + 1 samples: it does not grow with run time.
"""
from __future__ import annotations

_REST = (0.0, 0.0, 0.0, 0.0)


class TdeBuffer:
    def __init__(self, n_delay: int, h: float) -> None:
        if isinstance(n_delay, bool) or not isinstance(n_delay, int) or n_delay < 1:
            raise ValueError(f"tde-delay-steps = {n_delay!r} is not allowed: must be an integer >= 1")
        if not (h > 0.0 and h < float("inf")):
            raise ValueError(f"step = {h!r} is not allowed: must be finite and > 0")
        self.n = n_delay
        self.h = h
        self._size = n_delay + 1
        self._tau = [(0.0, 0.0)] * self._size
        self._dq = [(0.0, 0.0)] * self._size
        self._k_dq = -1  # index of the newest dq sample
        self._dq0 = (0.0, 0.0)  # dq(t_0), set by the first push_dq

    def _check_order(self, k: int) -> None:
        if k != self._k_dq + 1:
            raise ValueError(f"dq samples must arrive in order: got k = {k} after {self._k_dq}")

    def push_dq(self, k: int, dq1: float, dq2: float) -> None:
        """Record the measured link velocity at t_k (call once per k, in order)."""
        self._check_order(k)
        if k == 0:
            self._dq0 = (dq1, dq2)
        self._dq[k % self._size] = (dq1, dq2)
        self._k_dq = k

    def push_tau(self, k: int, tau1: float, tau2: float) -> None:
        """Record the torque applied over [t_k, t_{k+1}]."""
        self._tau[k % self._size] = (tau1, tau2)

    def _dq_at(self, j: int) -> tuple[float, float]:
        return self._dq0 if j <= 0 else self._dq[j % self._size]

    def delayed(self, k: int) -> tuple[float, float, float, float]:
        """(tau_delayed[1], tau_delayed[2], ddq_delayed[1], ddq_delayed[2]) at t_k.

        Requires dq up to t_k and tau up to t_{k-1}.
        """
        j = k - self.n
        if j < 0:
            return _REST
        return self._interval(j, self._dq_at(j + 1))

    def delayed_with(self, k: int, dq1: float, dq2: float) -> tuple[float, float, float, float]:
        """What ``push_dq(k, dq1, dq2)`` followed by ``delayed(k)`` returns, recording nothing."""
        self._check_order(k)
        j = k - self.n
        if j < 0:
            return _REST
        return self._interval(j, (dq1, dq2) if j + 1 == k else self._dq_at(j + 1))

    def _interval(self, j: int, dq_end: tuple[float, float]) -> tuple[float, float, float, float]:
        """tau over [t_j, t_{j+1}] and the backward difference of dq over it, dq(t_{j+1}) = dq_end."""
        t1, t2 = self._tau[j % self._size]
        a1, a2 = self._dq_at(j)
        b1, b2 = dq_end
        h = self.h
        return t1, t2, (b1 - a1) / h, (b2 - a2) / h
