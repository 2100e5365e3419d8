"""References for the plant, written from the paper independently of plant_fmu (only its parameters).

* :func:`model_rhs`: eqs. (1)-(3), (29)-(32) typed in again, with either row 2 of eq. (30);
* :func:`plain_rk4`: textbook classical RK4 with equal sub-steps;
* :func:`smooth_reference`: DOP853 on :func:`model_rhs` over stretches without a velocity reversal;
* :class:`StickSlipReference`: event-resolving DOP853 for Coulomb friction as stick-slip.

The torque is held over each communication interval of length ``h``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol, TypeAlias, cast

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from plant_fmu.params import PlantParams

H = 1e-3  # communication step of the test runs (s)

#: a state (q1, q2, dq1, dq2, th1, th2, dth1, dth2): a list or tuple, or solve_ivp's array
State: TypeAlias = Sequence[float] | NDArray[np.float64]
#: friction modes (s1, s2), each +1, -1 (slipping) or 0 (stuck)
Modes: TypeAlias = Sequence[int]


class Event(Protocol):
    """A solve_ivp event function of (t, y) with the attributes solve_ivp reads."""

    terminal: bool
    direction: int

    def __call__(self, t: float, y: NDArray[np.float64]) -> float: ...


def gravity(p: PlantParams, q1: float, q2: float) -> tuple[float, float]:
    """G(q) of eq. (31)."""
    c12 = math.cos(q1 + q2)
    return (p.l2 * p.m2 * p.g * c12 + p.l1 * (p.m1 + p.m2) * p.g * math.cos(q1), p.l2 * p.m2 * p.g * c12)


def model_rhs(p: PlantParams, t: float, x: State, tau1: float, tau2: float,
              coriolis: str = "physical") -> tuple[float, ...]:
    """dx/dt of eqs. (1)-(3), (29)-(32), friction with sign(0) = 0.

    ``coriolis="paper"`` uses the second row of eq. (30) as printed, l1 l2 m2 s2 dq2^2;
    ``"physical"`` uses l1 l2 m2 s2 dq1^2.
    """
    q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
    b = p.l1 * p.l2 * p.m2
    s2, c2 = math.sin(q2), math.cos(q2)
    m11 = p.l2 ** 2 * p.m2 + 2.0 * b * c2 + p.l1 ** 2 * (p.m1 + p.m2)
    m12 = p.l2 ** 2 * p.m2 + b * c2
    m22 = p.l2 ** 2 * p.m2
    cor1 = -b * s2 * dq2 ** 2 - 2.0 * b * s2 * dq1 * dq2
    cor2 = b * s2 * (dq1 ** 2 if coriolis == "physical" else dq2 ** 2)
    g1, g2 = gravity(p, q1, q2)
    f1 = p.F_v[0] * dq1 + p.F_c[0] * float(np.sign(dq1))
    f2 = p.F_v[1] * dq2 + p.F_c[1] * float(np.sign(dq2))
    td = p.tau_d_amplitude * math.sin(p.tau_d_frequency * t)
    tj1 = p.k_p[0] * (th1 - q1) + p.k_d[0] * (dth1 - dq1)
    tj2 = p.k_p[1] * (th2 - q2) + p.k_d[1] * (dth2 - dq2)
    r1 = tj1 - cor1 - g1 - f1 - td
    r2 = tj2 - cor2 - g2 - f2 - td
    det = m11 * m22 - m12 * m12
    return (dq1, dq2, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det, dth1, dth2,
            (tau1 - p.D_m[0] * dth1 - tj1) / p.J[0], (tau2 - p.D_m[1] * dth2 - tj2) / p.J[1])


def plain_rk4(f: Callable[[float, list[float], float, float], Sequence[float]], t: float, h: float, x: State, n: int,
              tau1: float, tau2: float) -> list[float]:
    """Textbook classical RK4, n equal sub-steps over [t, t + h], on f(t, x, tau1, tau2)."""
    x = list(x)
    dt = h / n
    hd = 0.5 * dt
    for j in range(n):
        t0 = t + j * dt
        k1 = f(t0, x, tau1, tau2)
        k2 = f(t0 + hd, [a + hd * b for a, b in zip(x, k1)], tau1, tau2)
        k3 = f(t0 + hd, [a + hd * b for a, b in zip(x, k2)], tau1, tau2)
        k4 = f(t0 + dt, [a + dt * b for a, b in zip(x, k3)], tau1, tau2)
        x = [a + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x


def _terminal(event: Callable[..., float], direction: int = 0) -> Event:
    """``event`` marked as a terminal solve_ivp event, crossing zero in ``direction``."""
    marked = cast(Event, event)
    marked.terminal = True
    marked.direction = direction
    return marked


def smooth_reference(params: PlantParams, x0: State, taus: Sequence[tuple[float, float]], rtol: float = 1e-12,
                     atol: float = 1e-14, h: float = H) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DOP853 on :func:`model_rhs`, interval by interval with the held torque.

    A terminal event at dq_i = 0 stops with an AssertionError: this reference is
    only for stretches without a velocity reversal (where the RHS is smooth).
    Returns the states at the interval ends and the min/max of dq over all steps.
    """
    events = [_terminal(lambda t, y, i=i: y[2 + i]) for i in range(2)]
    x = np.array(x0, dtype=float)
    out = [x.copy()]
    lo = np.array(x[2:4])
    hi = np.array(x[2:4])
    for k, tau in enumerate(taus):
        sol = solve_ivp(lambda t, y, tau=tau: model_rhs(params, t, y, *tau), (k * h, (k + 1) * h), x,
                        method="DOP853", rtol=rtol, atol=atol, events=events)
        assert sol.status == 0, f"dq changes sign in the reference at t = {sol.t[-1]:.6f} s: not a smooth stretch"
        lo = np.minimum(lo, sol.y[2:4].min(axis=1))
        hi = np.maximum(hi, sol.y[2:4].max(axis=1))
        x = sol.y[:, -1]
        out.append(x.copy())
    return np.array(out), lo, hi


class StickSlipReference:
    """Event-resolving reference for eq. (2) with Coulomb friction (Filippov / Karnopp).

    Every joint has a mode s_i in {+1, -1, 0}. Slipping (s_i = +-1): friction
    F_v dq_i + F_c s_i, with a terminal event when dq_i reaches 0. Stuck (s_i = 0):
    dq_i = 0 and ddq_i = 0 are imposed, and the friction torque f_i is whatever keeps
    them, i.e. it solves the coupled equations with the other joint free:

        joint 1 stuck: ddq2 = (r2 - f2) / M22, f1 = r1 - M12 ddq2
        both stuck:    f = r

    where r is the non-friction torque tau_j - C dq - G - tau_d. A stuck joint is
    released (terminal event) when |f_i| reaches F_c_i, in the direction of f_i. At
    every event the modes of all joints at zero velocity are recomputed as the unique
    combination that satisfies Coulomb's law (stuck: |f_i| <= F_c_i; starting to
    slip with s_i: s_i ddq_i >= 0); uniqueness holds because M is positive definite
    (it is the minimiser of 1/2 a'Ma - r'a + sum F_c_i |a_i|). Between events DOP853
    integrates a smooth right-hand side.
    """

    def __init__(self, params: PlantParams, rtol: float = 1e-11, atol: float = 1e-13) -> None:
        self.p = params
        self.rtol, self.atol = rtol, atol
        p = params
        self.b = p.l1 * p.l2 * p.m2
        self.a = p.l2 ** 2 * p.m2 + p.l1 ** 2 * (p.m1 + p.m2)
        self.c = p.l2 ** 2 * p.m2
        self.events: list[tuple[float, int, str, tuple[int, ...]]] = []  # (t, joint, what, modes after)
        self.max_violation = 0.0

    def _parts(self, t: float, x: State) -> tuple[float, float, float, float, float, float, float]:
        p = self.p
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        s2, c2 = math.sin(q2), math.cos(q2)
        m11, m12, m22 = self.a + 2.0 * self.b * c2, self.c + self.b * c2, self.c
        tj1 = p.k_p[0] * (th1 - q1) + p.k_d[0] * (dth1 - dq1)
        tj2 = p.k_p[1] * (th2 - q2) + p.k_d[1] * (dth2 - dq2)
        td = p.tau_d_amplitude * math.sin(p.tau_d_frequency * t)
        g1, g2 = gravity(p, q1, q2)
        r1 = tj1 + self.b * s2 * (dq2 * dq2 + 2.0 * dq1 * dq2) - g1 - td
        r2 = tj2 - self.b * s2 * dq1 * dq1 - g2 - td
        return m11, m12, m22, r1, r2, tj1, tj2

    def accelerations(self, t: float, x: State, modes: Modes) -> tuple[float, float, float, float, float, float]:
        """(ddq1, ddq2, f1, f2, tj1, tj2) in the given modes (f_i: friction torque on joint i)."""
        p = self.p
        m11, m12, m22, r1, r2, tj1, tj2 = self._parts(t, x)
        s1, s2 = modes
        f1 = p.F_v[0] * x[2] + p.F_c[0] * s1
        f2 = p.F_v[1] * x[3] + p.F_c[1] * s2
        if s1 and s2:
            a1, a2 = r1 - f1, r2 - f2
            det = m11 * m22 - m12 * m12
            dd1, dd2 = (m22 * a1 - m12 * a2) / det, (m11 * a2 - m12 * a1) / det
        elif s2:  # joint 1 stuck
            dd1, dd2 = 0.0, (r2 - f2) / m22
            f1 = r1 - m12 * dd2
        elif s1:  # joint 2 stuck
            dd1, dd2 = (r1 - f1) / m11, 0.0
            f2 = r2 - m12 * dd1
        else:
            dd1 = dd2 = 0.0
            f1, f2 = r1, r2
        return dd1, dd2, f1, f2, tj1, tj2

    def rhs(self, t: float, x: State, tau: Sequence[float], modes: Modes) -> list[float]:
        p = self.p
        dd1, dd2, _, _, tj1, tj2 = self.accelerations(t, x, modes)
        return [x[2] if modes[0] else 0.0, x[3] if modes[1] else 0.0, dd1, dd2, x[6], x[7],
                (tau[0] - p.D_m[0] * x[6] - tj1) / p.J[0], (tau[1] - p.D_m[1] * x[7] - tj2) / p.J[1]]

    def consistent_modes(self, t: float, x: State, modes: Modes, no_stick: Sequence[int] = ()) -> list[int]:
        """Modes for the joints at exactly zero velocity that satisfy Coulomb's law."""
        fc = self.p.F_c
        free = [i for i in range(2) if x[2 + i] == 0.0]
        choices = [((-1, 1) if i in no_stick else (-1, 0, 1)) if i in free else (modes[i],) for i in range(2)]
        best = None
        for m in ((a, b) for a in choices[0] for b in choices[1]):
            dd1, dd2, f1, f2, _, _ = self.accelerations(t, x, m)
            viol = -math.inf
            for i, dd, f in ((0, dd1, f1), (1, dd2, f2)):
                if i in free:
                    viol = max(viol, abs(f) - fc[i] if m[i] == 0 else -m[i] * dd)
            if best is None or viol < best[0]:
                best = (viol, m)
        assert best is not None  # the loop tries at least one mode set
        if free:
            self.max_violation = max(self.max_violation, best[0])
        return list(best[1])

    def initial_modes(self, t: float, x: State) -> list[int]:
        return self.consistent_modes(t, x, [int(np.sign(x[2])), int(np.sign(x[3]))])

    def step(self, t0: float, t1: float, x: State, tau: Sequence[float], modes: Modes) -> tuple[list[float], list[int]]:
        """Integrate [t0, t1] with tau held, resolving every reversal, stick and release."""
        p = self.p
        x = [float(v) for v in x]
        modes = list(modes)
        t = t0
        for _ in range(100):
            m = tuple(modes)
            events, kinds = [], []
            for i in range(2):
                if m[i]:
                    events.append(_terminal(lambda tt, y, i=i, s=m[i]: s * y[2 + i], -1))
                    kinds.append((i, 0))
                else:
                    for sg in (1, -1):
                        events.append(_terminal(
                            lambda tt, y, i=i, sg=sg, m=m: sg * self.accelerations(tt, y, m)[2 + i] - p.F_c[i], 1))
                        kinds.append((i, sg))
            sol = solve_ivp(lambda tt, y, m=m: self.rhs(tt, y, tau, m), (t, t1), x, method="DOP853",
                            rtol=self.rtol, atol=self.atol, events=events)
            if sol.status == 0:
                return list(sol.y[:, -1]), modes
            assert sol.status == 1, sol.message
            t, j = min((sol.t_events[j][0], j) for j in range(len(events)) if len(sol.t_events[j]))
            x = list(sol.y_events[j][0])
            i, sg = kinds[j]
            if sg == 0:  # joint i reached zero velocity
                x[2 + i] = 0.0
                modes = self.consistent_modes(t, x, modes)
                self.events.append((t, i, "stop", tuple(modes)))
            else:  # stuck joint i breaks loose in direction sg
                modes[i] = sg
                modes = self.consistent_modes(t, x, modes, no_stick=(i,))
                self.events.append((t, i, "release", tuple(modes)))
        raise RuntimeError(f"more than 100 friction events in [{t0}, {t1}]")

    def run(self, x0: State, taus: Sequence[tuple[float, float]], h: float = H) -> tuple[np.ndarray, np.ndarray]:
        """States and modes at t_k = k h, k = 0..len(taus), tau held over each interval."""
        x = [float(v) for v in x0]
        modes = self.initial_modes(0.0, x)
        xs, ms = [x], [tuple(modes)]
        for k, tau in enumerate(taus):
            x, modes = self.step(k * h, (k + 1) * h, x, tau, modes)
            xs.append(x)
            ms.append(tuple(modes))
        return np.array(xs), np.array(ms)
