"""Dynamics of the cable-driven 2-DOF flexible-joint manipulator, paper eqs. (1)-(3) and (29)-(32).

    J ddtheta + D_m dtheta + tau_j = tau                          (1)
    M(q) ddq + C(q, dq) dq + G(q) + F(dq) + tau_d = tau_j          (2)
    tau_j = k_p (theta - q) + k_d (dtheta - dq)                    (3)

with M (29), C dq (30), G (31) and F (32), sign(0) = 0. The second row of (30) is the
physical ``l1 l2 m2 s2 dq1^2``: the printed ``l1 l2 m2 s2 dq2^2`` is not the Coriolis
force of this M (dM/dt - 2C is then not skew-symmetric, and energy is not conserved).

The model has two forms. The methods of :class:`CablePlantModel` write it as above
(:meth:`~CablePlantModel.derivatives`); :func:`fast_rhs` writes it as one function of
plain floats with the constants bound, and that is what the integrator calls.

:meth:`CablePlantModel.step` is classical RK4 with ``n_substeps`` equal sub-steps, the
motor torque held over the step and the disturbance evaluated at the stage times.
Coulomb friction is a stick-slip law: velocity reversals, sticking and release are
located inside the sub-steps, and a stuck joint's velocity is exactly 0.0. How, and
how it is checked: ``docs/plant.md``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from math import cos, sin

from .params import PlantParams

#: friction events resolved per sub-step before the first-order fallback
MAX_EVENTS = 12
#: a stuck joint within this fraction of F_c (or above) at a release candidate is released
RELEASE_RTOL = 1e-9
#: the largest |q|, |dq|, |theta|, |dtheta| (rad, rad/s) a step may reach: beyond it the plant has diverged
MAX_STATE = 1e9

Accelerations = tuple[float, float, float, float, float, float]


class PlantDiverged(ArithmeticError):
    """The plant state left the bound MAX_STATE (or a step's arithmetic failed): the model diverged."""


class CablePlantModel:
    """State, right-hand side and fixed-step integrator of the plant.

    ``state`` is the list ``[q1, q2, dq1, dq2, th1, th2, dth1, dth2]`` (rad, rad/s) and
    the whole state: a joint is stuck when its velocity is exactly 0.0 and the friction
    needed to hold it is within F_c.
    """

    def __init__(self, params: PlantParams | None = None) -> None:
        self._params = params if params is not None else PlantParams()
        self._rk4, self._accel, self._modes, self._stats = _make_integrator(self._params)
        self.reset()

    @property
    def params(self) -> PlantParams:
        """The parameters (read-only: the integrator binds them at construction)."""
        return self._params

    def reset(self) -> None:
        """Initial state of the parameters; a joint with dq_0 = 0 is decided by the first step."""
        p = self.params
        self.state = [p.q_0[0], p.q_0[1], p.dq_0[0], p.dq_0[1],
                      p.theta_0[0], p.theta_0[1], p.dtheta_0[0], p.dtheta_0[1]]
        self._stats[:] = [0] * len(self._stats)

    def get_state(self) -> tuple[list[float], list[int]]:
        """(state, friction counters): a copy of everything :meth:`step` changes."""
        return list(self.state), list(self._stats)

    def set_state(self, saved: tuple[list[float], list[int]]) -> None:
        """Restore a copy of :meth:`get_state`."""
        self.state = list(saved[0])
        self._stats[:] = saved[1]

    # ------------------------------------------------------------------ model
    def disturbance(self, t: float) -> float:
        """tau_d at time t, the same on both joints (N.m)."""
        p = self.params
        return p.tau_d_amplitude * math.sin(p.tau_d_frequency * t)

    def mass_matrix(self, q2: float) -> tuple[float, float, float]:
        """(M11, M12, M22) of eq. (29) (kg.m2)."""
        p = self.params
        b = p.l1 * p.l2 * p.m2
        c2 = math.cos(q2)
        m22 = p.l2 ** 2 * p.m2
        return m22 + 2.0 * b * c2 + p.l1 ** 2 * (p.m1 + p.m2), m22 + b * c2, m22

    def coriolis(self, q2: float, dq1: float, dq2: float) -> tuple[float, float]:
        """C(q, dq) dq of eq. (30), second row l1 l2 m2 s2 dq1^2 (N.m)."""
        p = self.params
        bs2 = p.l1 * p.l2 * p.m2 * math.sin(q2)
        return -bs2 * dq2 ** 2 - 2.0 * bs2 * dq1 * dq2, bs2 * dq1 ** 2

    def gravity(self, q1: float, q2: float) -> tuple[float, float]:
        """G(q) of eq. (31) (N.m)."""
        p = self.params
        g12 = p.l2 * p.m2 * p.g * math.cos(q1 + q2)
        return g12 + p.l1 * (p.m1 + p.m2) * p.g * math.cos(q1), g12

    def friction(self, dq1: float, dq2: float) -> tuple[float, float]:
        """F(dq) of eq. (32) with sign(0) = 0 (N.m)."""
        p = self.params
        return p.F_v[0] * dq1 + p.F_c[0] * _sign(dq1), p.F_v[1] * dq2 + p.F_c[1] * _sign(dq2)

    def joint_torque(self, x: Sequence[float]) -> tuple[float, float]:
        """tau_j of eq. (3) at state x (N.m)."""
        p = self.params
        return (p.k_p[0] * (x[4] - x[0]) + p.k_d[0] * (x[6] - x[2]),
                p.k_p[1] * (x[5] - x[1]) + p.k_d[1] * (x[7] - x[3]))

    def derivatives(self, t: float, x: Sequence[float], tau1: float, tau2: float) -> tuple[float, ...]:
        """dx/dt of eqs. (1)-(3) at time t, state x, motor torque (tau1, tau2).

        This is the smooth model, eq. (32) with sign(0) = 0. The integrator follows it
        wherever no velocity is zero; at a zero velocity it applies the stick-slip law
        (:meth:`friction_modes`).
        """
        p = self.params
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        m11, m12, m22 = self.mass_matrix(q2)
        c1, c2 = self.coriolis(q2, dq1, dq2)
        g1, g2 = self.gravity(q1, q2)
        f1, f2 = self.friction(dq1, dq2)
        tj1, tj2 = self.joint_torque(x)
        td = self.disturbance(t)
        r1 = tj1 - c1 - g1 - f1 - td  # eq. (2): M ddq = r
        r2 = tj2 - c2 - g2 - f2 - td
        det = m11 * m22 - m12 * m12
        return (dq1, dq2, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det, dth1, dth2,
                (tau1 - p.D_m[0] * dth1 - tj1) / p.J[0], (tau2 - p.D_m[1] * dth2 - tj2) / p.J[1])

    def energy(self, x: Sequence[float] | None = None) -> float:
        """Total mechanical energy at state x (default: the current one): kinetic, spring, gravity (J).

        Gravity potential V(q) = l1 (m1 + m2) g sin(q1) + l2 m2 g sin(q1 + q2), dV/dq = G(q).
        """
        p = self.params
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = self.state if x is None else x
        m11, m12, m22 = self.mass_matrix(q2)
        kin_link = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
        kin_motor = 0.5 * (p.J[0] * dth1 * dth1 + p.J[1] * dth2 * dth2)
        spring = 0.5 * (p.k_p[0] * (th1 - q1) ** 2 + p.k_p[1] * (th2 - q2) ** 2)
        grav = p.l1 * (p.m1 + p.m2) * p.g * math.sin(q1) + p.l2 * p.m2 * p.g * math.sin(q1 + q2)
        return kin_link + kin_motor + spring + grav

    # ------------------------------------------------------------ integrator
    def friction_modes(self, t: float, x: Sequence[float] | None = None) -> tuple[int, int]:
        """Friction mode per joint at state x (default: the current one) and time t.

        +1 / -1: slipping in that direction (sign of dq, or at dq = 0 the direction
        the joint breaks loose in); 0: stuck (dq = 0 and |F_req| <= F_c).
        """
        s1, s2 = self._modes(t, self.state if x is None else x)
        return int(s1), int(s2)

    @property
    def friction_stats(self) -> dict[str, int]:
        """Counters since reset(): sub-steps on the event path, stops, releases, fallbacks."""
        s = self._stats
        return {"event_path_substeps": s[0], "stops": s[1], "releases": s[2], "fallbacks": s[3]}

    def step(self, t: float, h: float, tau1: float, tau2: float) -> None:
        """Advance the state from t to t + h with tau held (RK4, n_substeps, stick-slip)."""
        try:
            x = self._rk4(t, h, tau1, tau2, self.state, self.params.n_substeps)
        except (ArithmeticError, ValueError) as exc:  # an overflow or a math domain error inside the step
            raise PlantDiverged(f"the plant diverged in the step from t = {t:.6g} s (tau = {tau1!r}, {tau2!r} N.m): "
                                f"{type(exc).__name__}: {exc}") from None
        if not (max(map(abs, x)) <= MAX_STATE and math.isfinite(sum(x))):
            raise PlantDiverged(
                f"the plant diverged in the step from t = {t:.6g} s (tau = {tau1!r}, {tau2!r} N.m): plant state is "
                f"not finite or beyond |q|, |dq|, |theta|, |dtheta| <= {MAX_STATE:g} rad, rad/s: {x!r}")
        self.state = x

    def outputs(self, t: float) -> list[float]:
        """[q1, q2, dq1, dq2, ddq1, ddq2, th1, th2, dth1, dth2, tau_j1, tau_j2] at time t.

        ddq is the stick-slip acceleration (0.0 for a stuck joint); it does not depend on tau.
        """
        x = self.state
        ddq1, ddq2 = self._accel(t, x)
        tj1, tj2 = self.joint_torque(x)
        return [x[0], x[1], x[2], x[3], ddq1, ddq2, x[4], x[5], x[6], x[7], tj1, tj2]


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def fast_rhs(p: PlantParams) -> Callable[..., Accelerations]:
    """The right-hand side of eqs. (1)-(3), (29)-(32) in given friction modes, constants of p bound.

    ``rhs(td, q1, q2, dq1, dq2, th1, th2, dth1, dth2, tau1, tau2, s1, s2)`` returns
    ``(ddq1, ddq2, ddth1, ddth2, F1, F2)`` at disturbance td. s_i = +-1.0: joint i
    slips, friction F_v dq_i + F_c s_i (smooth in the state for fixed s_i). s_i = 0.0:
    joint i is stuck (its dq_i must be 0), ddq_i = 0 and F_i is the friction torque
    that holds it, from eq. (2) with the other joint free; F_i of a slipping joint is
    0.0. Plain floats in and out: the integrator calls it at every RK4 stage.
    """
    A = p.l2 * p.l2 * p.m2 + p.l1 * p.l1 * (p.m1 + p.m2)
    B = p.l1 * p.l2 * p.m2
    C = p.l2 * p.l2 * p.m2
    B2 = 2.0 * B
    g1 = p.l1 * (p.m1 + p.m2) * p.g
    g2 = p.l2 * p.m2 * p.g
    kp1, kp2 = p.k_p
    kd1, kd2 = p.k_d
    fv1, fv2 = p.F_v
    fc1, fc2 = p.F_c
    dm1, dm2 = p.D_m
    ij1, ij2 = 1.0 / p.J[0], 1.0 / p.J[1]

    def rhs(td, q1, q2, dq1, dq2, th1, th2, dth1, dth2, tau1, tau2, s1, s2,
            A=A, B=B, C=C, B2=B2, g1=g1, g2=g2, kp1=kp1, kp2=kp2, kd1=kd1, kd2=kd2, fv1=fv1, fv2=fv2,
            fc1=fc1, fc2=fc2, dm1=dm1, dm2=dm2, ij1=ij1, ij2=ij2):
        sn2 = sin(q2)
        c2 = cos(q2)
        c12 = cos(q1 + q2)
        m11 = A + B2 * c2  # M (29)
        m12 = C + B * c2
        tj1 = kp1 * (th1 - q1) + kd1 * (dth1 - dq1)  # tau_j (3)
        tj2 = kp2 * (th2 - q2) + kd2 * (dth2 - dq2)
        bs2 = B * sn2  # C dq (30)
        gc12 = g2 * c12  # G (31)
        e1 = (tau1 - dm1 * dth1 - tj1) * ij1  # ddtheta (1)
        e2 = (tau2 - dm2 * dth2 - tj2) * ij2
        if s1 and s2:  # both slip: M ddq = tau_j - C dq - G - F - tau_d (2)
            r1 = tj1 + bs2 * (dq2 * dq2 + 2.0 * dq1 * dq2) - (gc12 + g1 * cos(q1)) - (fv1 * dq1 + fc1 * s1) - td
            r2 = tj2 - bs2 * dq1 * dq1 - gc12 - (fv2 * dq2 + fc2 * s2) - td
            det = m11 * C - m12 * m12
            return ((C * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det, e1, e2, 0.0, 0.0)
        r1 = tj1 + bs2 * (dq2 * dq2 + 2.0 * dq1 * dq2) - (gc12 + g1 * cos(q1)) - td
        r2 = tj2 - bs2 * dq1 * dq1 - gc12 - td
        if s2:  # joint 1 stuck
            a2 = (r2 - (fv2 * dq2 + fc2 * s2)) / C
            return (0.0, a2, e1, e2, r1 - m12 * a2, 0.0)
        if s1:  # joint 2 stuck
            a1 = (r1 - (fv1 * dq1 + fc1 * s1)) / m11
            return (a1, 0.0, e1, e2, 0.0, r2 - m12 * a1)
        return (0.0, 0.0, e1, e2, r1, r2)

    return rhs


def _make_integrator(p: PlantParams):
    """Closures ``(rk4, accel, modes, stats)``: the stick-slip RK4 integrator on :func:`fast_rhs`.

    The method is described in docs/plant.md. ``stats`` counts event-path sub-steps,
    stops, releases and fallbacks.
    """
    rhs = fast_rhs(p)
    fc1, fc2 = p.F_c
    amp, omega = p.tau_d_amplitude, p.tau_d_frequency
    tol1, tol2 = RELEASE_RTOL * fc1, RELEASE_RTOL * fc2
    stats = [0, 0, 0, 0]

    def enumerate_modes(td, x, tau1, tau2, c1, c2):
        """The Coulomb-consistent pair among the allowed modes c1 x c2 (least violation)."""
        best = None
        for s1 in c1:
            for s2 in c2:
                k = rhs(td, *x, tau1, tau2, s1, s2)
                viol = -math.inf
                if len(c1) > 1:
                    viol = max(viol, abs(k[4]) - fc1 if s1 == 0.0 else -s1 * k[0])
                if len(c2) > 1:
                    viol = max(viol, abs(k[5]) - fc2 if s2 == 0.0 else -s2 * k[1])
                if best is None or viol < best[0]:
                    best = (viol, s1, s2, k)
        return best[1], best[2], best[3]

    def decide(td, x, tau1, tau2, force1=0.0, force2=0.0):
        """Modes at state x and the right-hand side in them: (s1, s2, rhs values).

        A joint with dq != 0 slips with sign(dq). A joint at dq = 0 sticks if the
        friction that holds it is within F_c and slips in the direction of the net
        torque otherwise; force_i = +-1 means joint i is being released (no stick).
        """
        dq1, dq2 = x[2], x[3]
        s1 = 1.0 if dq1 > 0.0 else (-1.0 if dq1 < 0.0 else (1.0 if fc1 == 0.0 else 0.0))
        s2 = 1.0 if dq2 > 0.0 else (-1.0 if dq2 < 0.0 else (1.0 if fc2 == 0.0 else 0.0))
        if force1 or force2:
            c1 = (-1.0, 1.0) if force1 else ((-1.0, 0.0, 1.0) if s1 == 0.0 else (s1,))
            c2 = (-1.0, 1.0) if force2 else ((-1.0, 0.0, 1.0) if s2 == 0.0 else (s2,))
            if len(c1) == 1 or len(c2) == 1:  # one free joint: the direction of its net torque
                k = rhs(td, *x, tau1, tau2, 0.0 if force1 else s1, 0.0 if force2 else s2)
                if force1:
                    s1 = 1.0 if k[4] > 0.0 else -1.0
                    c1 = (s1,)
                if force2:
                    s2 = 1.0 if k[5] > 0.0 else -1.0
                    c2 = (s2,)
                if len(c1) == 1 and len(c2) == 1:
                    return s1, s2, rhs(td, *x, tau1, tau2, s1, s2)
            return enumerate_modes(td, x, tau1, tau2, c1, c2)
        k = rhs(td, *x, tau1, tau2, s1, s2)
        if s1 and s2:
            return s1, s2, k
        if s1:  # joint 2 at zero
            if abs(k[5]) <= fc2:
                return s1, 0.0, k
            s2 = 1.0 if k[5] > 0.0 else -1.0
            return s1, s2, rhs(td, *x, tau1, tau2, s1, s2)
        if s2:  # joint 1 at zero
            if abs(k[4]) <= fc1:
                return 0.0, s2, k
            s1 = 1.0 if k[4] > 0.0 else -1.0
            return s1, s2, rhs(td, *x, tau1, tau2, s1, s2)
        if abs(k[4]) <= fc1 and abs(k[5]) <= fc2:  # both at zero and held
            return 0.0, 0.0, k
        return enumerate_modes(td, x, tau1, tau2, (-1.0, 0.0, 1.0), (-1.0, 0.0, 1.0))

    def segment(L, x, tau1, tau2, s1, s2, k, tdm, tde):
        """One RK4 step of length L from x in fixed modes; k = rhs at x, tdm / tde the disturbance
        at the middle / end. Returns (x at the end, smooth): smooth when every stage velocity and
        the end velocity of each joint is nonzero with the sign s_i."""
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        hd = 0.5 * L
        s6 = L / 6.0
        a1, a2, a3, a4 = k[0], k[1], k[2], k[3]
        v1, v2, v3, v4 = dq1 + hd * a1, dq2 + hd * a2, dth1 + hd * a3, dth2 + hd * a4
        b1, b2, b3, b4, _, _ = rhs(tdm, q1 + hd * dq1, q2 + hd * dq2, v1, v2,
                                   th1 + hd * dth1, th2 + hd * dth2, v3, v4, tau1, tau2, s1, s2)
        w1, w2, w3, w4 = dq1 + hd * b1, dq2 + hd * b2, dth1 + hd * b3, dth2 + hd * b4
        c1, c2, c3, c4, _, _ = rhs(tdm, q1 + hd * v1, q2 + hd * v2, w1, w2,
                                   th1 + hd * v3, th2 + hd * v4, w3, w4, tau1, tau2, s1, s2)
        z1, z2, z3, z4 = dq1 + L * c1, dq2 + L * c2, dth1 + L * c3, dth2 + L * c4
        d1, d2, d3, d4, _, _ = rhs(tde, q1 + L * w1, q2 + L * w2, z1, z2,
                                   th1 + L * w3, th2 + L * w4, z3, z4, tau1, tau2, s1, s2)
        n1 = dq1 + s6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        n2 = dq2 + s6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        smooth = (((v1 > 0.0 and w1 > 0.0 and z1 > 0.0 and n1 > 0.0) if s1 > 0.0
                   else (s1 < 0.0 and v1 < 0.0 and w1 < 0.0 and z1 < 0.0 and n1 < 0.0))
                  and ((v2 > 0.0 and w2 > 0.0 and z2 > 0.0 and n2 > 0.0) if s2 > 0.0
                       else (s2 < 0.0 and v2 < 0.0 and w2 < 0.0 and z2 < 0.0 and n2 < 0.0)))
        return (q1 + s6 * (dq1 + 2.0 * v1 + 2.0 * w1 + z1),
                q2 + s6 * (dq2 + 2.0 * v2 + 2.0 * w2 + z2),
                n1, n2,
                th1 + s6 * (dth1 + 2.0 * v3 + 2.0 * w3 + z3),
                th2 + s6 * (dth2 + 2.0 * v4 + 2.0 * w4 + z4),
                dth1 + s6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
                dth2 + s6 * (a4 + 2.0 * b4 + 2.0 * c4 + d4)), smooth

    def substep_events(t0, t1, td0, td1, x, tau1, tau2, cache):
        """Integrate [t0, t1] resolving stops and releases; returns (x, (s1, s2, k) at t1)."""
        stats[0] += 1
        t = t0
        if cache is not None:
            s1, s2, k = cache
            dq1, dq2 = x[2], x[3]
            # the cached modes still hold: slip with the velocity's sign, or stuck within F_c
            if not (((s1 * dq1 > 0.0) if s1 else (dq1 == 0.0 and abs(k[4]) <= fc1))
                    and ((s2 * dq2 > 0.0) if s2 else (dq2 == 0.0 and abs(k[5]) <= fc2))):
                cache = None
        if cache is None:
            s1, s2, k = decide(td0, x, tau1, tau2)
        hold1 = hold2 = False  # joint held stuck to the end of the sub-step (no forward excursion)
        prev1 = prev2 = None  # last point (t, |F|) below F_c of a release search
        tda = td0  # disturbance at t
        for _ in range(MAX_EVENTS):
            L = t1 - t
            if L <= 0.0:
                return x, (s1, s2, k)
            tdm = amp * sin(omega * (t + 0.5 * L))
            xb = segment(L, x, tau1, tau2, s1, s2, k, tdm, td1)[0]
            kb = rhs(td1, *xb, tau1, tau2, s1, s2)
            if (((s1 * xb[2] >= 0.0) if s1 else (abs(kb[4]) <= fc1))
                    and ((s2 * xb[3] >= 0.0) if s2 else (abs(kb[5]) <= fc2))):
                return xb, (s1, s2, kb)  # no event (the common case of a stuck joint)
            # the earliest event in (t, t1]
            ev, th = 0, L
            for i, si in ((0, s1), (1, s2)):
                fc = fc1 if i == 0 else fc2
                if fc == 0.0:
                    continue
                if si:
                    vb = xb[2 + i]
                    if si * vb < 0.0:  # stopped inside
                        u = _hermite_root(si, x[2 + i], k[i], vb, kb[i], L)
                        if u < 0.0:  # released then stopped with no excursion: hold it from t
                            if i == 0:
                                hold1 = True
                            else:
                                hold2 = True
                            ev, th = -1, 0.0
                            break
                        if u * L < th or ev == 0:
                            ev, th = 1 + i, u * L
                elif not (hold1 if i == 0 else hold2):
                    Fb = abs(kb[4 + i])
                    if Fb > fc:  # breaks loose inside
                        Fa = abs(k[4 + i])
                        prev = prev1 if i == 0 else prev2
                        if prev is not None and Fa > prev[1]:  # secant through the last two points
                            thi = (fc - Fa) * (t - prev[0]) / (Fa - prev[1])
                        else:
                            thi = L * (fc - Fa) / (Fb - Fa)
                        thi = min(max(thi, 0.0), L)
                        if thi < th or ev == 0:
                            ev, th = 3 + i, thi
            if ev == 0:
                return xb, (s1, s2, kb)
            if ev == -1:  # re-decide at t with the hold
                s1, s2, k = _held(tda, x, tau1, tau2, s1, s2, k, hold1, hold2)
                stats[3] += 1
                continue
            te = t + th
            tde = amp * sin(omega * te)
            xe = segment(th, x, tau1, tau2, s1, s2, k, amp * sin(omega * (t + 0.5 * th)), tde)[0]
            ke = rhs(tde, *xe, tau1, tau2, s1, s2)
            if ev <= 2:  # stop of joint ev - 1: Newton shift onto dq = 0
                i = ev - 1
                stats[1] += 1
                acc = ke[i]
                delta = -xe[2 + i] / acc if acc != 0.0 else 0.0
                if te + delta > t1:
                    delta = t1 - te
                elif te + delta < t:
                    delta = t - te
                xe = [xe[0] + delta * xe[2], xe[1] + delta * xe[3], xe[2] + delta * ke[0], xe[3] + delta * ke[1],
                      xe[4] + delta * xe[6], xe[5] + delta * xe[7], xe[6] + delta * ke[2], xe[7] + delta * ke[3]]
                te = min(te + delta, t1)
                xe[2 + i] = 0.0
                # the other joint stopping at the same instant (within the shift)
                if s1 and i == 1 and s1 * xe[2] <= 0.0 and fc1:
                    xe[2] = 0.0
                if s2 and i == 0 and s2 * xe[3] <= 0.0 and fc2:
                    xe[3] = 0.0
                tde = amp * sin(omega * te)
                t, x, tda = te, tuple(xe), tde
                s1, s2, k = decide(tde, x, tau1, tau2)
                if hold1 or hold2:
                    s1, s2, k = _held(tde, x, tau1, tau2, s1, s2, k, hold1, hold2)
                prev1 = prev2 = None
            else:  # release candidate of joint ev - 3
                i = ev - 3
                Fe = abs(ke[4 + i])
                t, x, tda = te, xe, tde
                if Fe >= (fc1 - tol1 if i == 0 else fc2 - tol2):
                    stats[2] += 1
                    s1, s2, k = decide(tde, x, tau1, tau2, 1.0 if i == 0 else 0.0, 1.0 if i == 1 else 0.0)
                    if hold1 or hold2:
                        s1, s2, k = _held(tde, x, tau1, tau2, s1, s2, k, hold1, hold2)
                    prev1 = prev2 = None
                else:  # still held: same modes, go on searching from here
                    k = ke
                    if i == 0:
                        prev1 = (te, Fe)
                    else:
                        prev2 = (te, Fe)
        # fallback: fixed modes to t1, a velocity that crossed zero clamped to 0
        stats[3] += 1
        L = t1 - t
        if L <= 0.0:
            return x, (s1, s2, k)
        xb = list(segment(L, x, tau1, tau2, s1, s2, k, amp * sin(omega * (t + 0.5 * L)), td1)[0])
        if s1 * xb[2] < 0.0:
            xb[2] = 0.0
        if s2 * xb[3] < 0.0:
            xb[3] = 0.0
        return tuple(xb), None

    def _held(td, x, tau1, tau2, s1, s2, k, hold1, hold2):
        """Modes with the held joints forced stuck (their dq set to 0 beforehand)."""
        if (hold1 and s1) or (hold2 and s2):
            if hold1:
                s1 = 0.0
            if hold2:
                s2 = 0.0
            k = rhs(td, *x, tau1, tau2, s1, s2)
        return s1, s2, k


    def modes(t, x):
        """Friction modes at state x, time t."""
        s1, s2, _ = decide(amp * sin(omega * t), tuple(x), 0.0, 0.0)
        return s1, s2

    def accel(t, x):
        """Link acceleration ddq at state x and time t (independent of the motor torque)."""
        td = amp * sin(omega * t)
        dq1, dq2 = x[2], x[3]
        if dq1 != 0.0 and dq2 != 0.0:
            k = rhs(td, *x, 0.0, 0.0, 1.0 if dq1 > 0.0 else -1.0, 1.0 if dq2 > 0.0 else -1.0)
        else:
            k = decide(td, tuple(x), 0.0, 0.0)[2]
        return k[0], k[1]

    def rk4(t, h, tau1, tau2, x, n):
        """The state after [t, t + h] in n sub-steps, tau held."""
        x = tuple(x)
        dt = h / n
        hd = 0.5 * dt
        td1 = amp * sin(omega * t)
        cache = None  # (s1, s2, rhs) at the sub-step's start, from the previous one
        for j in range(n):
            t0 = t + j * dt
            td0 = td1  # the disturbance at t0 (the previous sub-step's end)
            tdm = amp * sin(omega * (t0 + hd))
            td1 = amp * sin(omega * (t0 + dt))
            q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
            if dq1 != 0.0 and dq2 != 0.0:
                # both slip: one RK4 step with the start's friction direction, accepted if no
                # velocity left that direction (then sign(dq) is the start's at every stage)
                s1 = 1.0 if dq1 > 0.0 else -1.0
                s2 = 1.0 if dq2 > 0.0 else -1.0
                k = rhs(td0, q1, q2, dq1, dq2, th1, th2, dth1, dth2, tau1, tau2, s1, s2)
                xe, smooth = segment(dt, x, tau1, tau2, s1, s2, k, tdm, td1)
                if smooth:
                    x, cache = xe, None
                    continue
                cache = (s1, s2, k)
            x, cache = substep_events(t0, t0 + dt, td0, td1, x, tau1, tau2, cache)
        return list(x)

    return rk4, accel, modes, stats


def _hermite_root(s, v0, a0, v1, a1, L):
    """First zero in (0, 1] of the cubic Hermite interpolant of a velocity over a segment.

    v0, a0 / v1, a1: velocity and acceleration at the segment's ends, L its length,
    s the slip direction (s v0 >= 0 > s v1). Returns u (the zero is at u L), or -1.0
    when v0 = 0 and the interpolant has no forward excursion (s p > 0) before it
    turns back. Newton with a bisection safeguard, to |du| <= 1e-14.
    """
    e1 = L * a0
    e2 = 3.0 * (v1 - v0) - L * (2.0 * a0 + a1)
    e3 = 2.0 * (v0 - v1) + L * (a0 + a1)
    if v0 == 0.0:  # p(u) = u (e1 + e2 u + e3 u^2): the zero of the quadratic factor
        if s * e1 <= 0.0:
            return -1.0
        e0, e1, e2, e3 = e1, e2, e3, 0.0
        u = e0 / (e0 - v1)
    else:
        e0 = v0
        u = v0 / (v0 - v1)
    lo, hi = 0.0, 1.0
    for _ in range(60):
        pv = ((e3 * u + e2) * u + e1) * u + e0
        if s * pv > 0.0:
            lo = u
        else:
            hi = u
        dp = (3.0 * e3 * u + 2.0 * e2) * u + e1
        un = u - pv / dp if dp != 0.0 else 0.5 * (lo + hi)
        if not lo < un < hi:
            un = 0.5 * (lo + hi)
        if abs(un - u) <= 1e-14:
            return un
        u = un
    return u
