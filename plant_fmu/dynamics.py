"""Dynamics of the cable-driven 2-DOF flexible-joint manipulator.

Equations (paper eqs. 1-3 and 29-32):

    J ddtheta + D_m dtheta + tau_j = tau                         (1)
    M(q) ddq + C(q, dq) dq + G(q) + F(dq) + tau_d = tau_j         (2)
    tau_j = k_p (theta - q) + k_d (dtheta - dq)                   (3)

with, writing B = l1 l2 m2,

    M11 = l2^2 m2 + 2 B c2 + l1^2 (m1 + m2),  M12 = M21 = l2^2 m2 + B c2,  M22 = l2^2 m2
    C dq = [-B s2 dq2^2 - 2 B s2 dq1 dq2,  B s2 dq1^2]            (30, see below)
    G    = [l2 m2 g c12 + l1 (m1 + m2) g c1,  l2 m2 g c12]        (31)
    F    = [F_v1 dq1 + F_c1 sign(dq1),  F_v2 dq2 + F_c2 sign(dq2)] (32), sign(0) = 0

Ambiguity 1 (design.md): the paper prints ``l1 l2 m2 s2 dq2^2`` in the second
row of (30). That term is not the Coriolis/centrifugal force of this inertia
matrix (it breaks the skew-symmetry of dM/dt - 2C and hence energy
conservation). We use the physical ``l1 l2 m2 s2 dq1^2`` (Jin et al. 2009 and
any textbook); ``tests/plant`` shows the difference through energy.

Integration: the classical 4th-order Runge-Kutta method with ``n_substeps``
equal sub-steps per communication step, the motor torque held constant over
the step (zero-order hold) and the disturbance evaluated at the sub-step times.
The Coulomb term makes the right-hand side discontinuous at dq_i = 0: across a
velocity reversal a fixed-step scheme is only first order accurate, and a link
that sticks (|net torque| < F_c at dq_i = 0) is represented by a velocity that
chatters within about F_c h / M of zero instead of an exact zero. The accuracy
this costs is measured against an event-resolving reference in the tests.

All arithmetic is scalar Python floats: this is a 2x2 system, and numpy's
per-call overhead would dominate.
"""
from __future__ import annotations

import math

from .params import PlantParams

STATE_NAMES = ("q[1]", "q[2]", "dq[1]", "dq[2]", "theta[1]", "theta[2]", "dtheta[1]", "dtheta[2]")


class PlantDiverged(ArithmeticError):
    """The plant state is no longer finite."""


class CablePlant:
    """State, right-hand side and fixed-step integrator of the plant.

    ``state`` is the list ``[q1, q2, dq1, dq2, th1, th2, dth1, dth2]``.
    """

    def __init__(self, params: PlantParams | None = None) -> None:
        self.params = params if params is not None else PlantParams()
        p = self.params
        self._A = p.l2 * p.l2 * p.m2 + p.l1 * p.l1 * (p.m1 + p.m2)
        self._B = p.l1 * p.l2 * p.m2
        self._C = p.l2 * p.l2 * p.m2
        self._g1 = p.l1 * (p.m1 + p.m2) * p.g
        self._g2 = p.l2 * p.m2 * p.g
        self._rk4, self._accel = _make_rk4(self)
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.state = [p.q_0[0], p.q_0[1], p.dq_0[0], p.dq_0[1],
                      p.theta_0[0], p.theta_0[1], p.dtheta_0[0], p.dtheta_0[1]]

    # ------------------------------------------------------------------ model
    def disturbance(self, t: float) -> float:
        p = self.params
        return p.tau_d_amplitude * math.sin(p.tau_d_frequency * t)

    def mass_matrix(self, q2: float) -> tuple[float, float, float]:
        """(M11, M12, M22) of eq. (29)."""
        c2 = math.cos(q2)
        return self._A + 2.0 * self._B * c2, self._C + self._B * c2, self._C

    def joint_torque(self, x) -> tuple[float, float]:
        """tau_j of eq. (3)."""
        p = self.params
        return (p.k_p[0] * (x[4] - x[0]) + p.k_d[0] * (x[6] - x[2]),
                p.k_p[1] * (x[5] - x[1]) + p.k_d[1] * (x[7] - x[3]))

    def derivatives(self, t: float, x, tau1: float, tau2: float):
        """dx/dt for state x at time t with motor torque (tau1, tau2)."""
        p = self.params
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        s2 = math.sin(q2)
        c2 = math.cos(q2)
        c12 = math.cos(q1 + q2)
        B = self._B
        m11 = self._A + 2.0 * B * c2
        m12 = self._C + B * c2
        m22 = self._C
        tj1 = p.k_p[0] * (th1 - q1) + p.k_d[0] * (dth1 - dq1)
        tj2 = p.k_p[1] * (th2 - q2) + p.k_d[1] * (dth2 - dq2)
        td = p.tau_d_amplitude * math.sin(p.tau_d_frequency * t)
        bs2 = B * s2
        cor1 = -bs2 * (dq2 * dq2 + 2.0 * dq1 * dq2)
        cor2 = bs2 * dq1 * dq1
        gc12 = self._g2 * c12
        f1 = p.F_v[0] * dq1 + (p.F_c[0] if dq1 > 0.0 else (-p.F_c[0] if dq1 < 0.0 else 0.0))
        f2 = p.F_v[1] * dq2 + (p.F_c[1] if dq2 > 0.0 else (-p.F_c[1] if dq2 < 0.0 else 0.0))
        r1 = tj1 - cor1 - (gc12 + self._g1 * math.cos(q1)) - f1 - td
        r2 = tj2 - cor2 - gc12 - f2 - td
        det = m11 * m22 - m12 * m12
        ddq1 = (m22 * r1 - m12 * r2) / det
        ddq2 = (m11 * r2 - m12 * r1) / det
        ddth1 = (tau1 - p.D_m[0] * dth1 - tj1) / p.J[0]
        ddth2 = (tau2 - p.D_m[1] * dth2 - tj2) / p.J[1]
        return (dq1, dq2, ddq1, ddq2, dth1, dth2, ddth1, ddth2)

    def link_acceleration(self, t: float, tau1: float = 0.0, tau2: float = 0.0) -> tuple[float, float]:
        """Exact ddq at the current state and time (it does not depend on tau)."""
        d = self.derivatives(t, self.state, tau1, tau2)
        return d[2], d[3]

    def energy(self, x=None) -> float:
        """Total mechanical energy: link and motor kinetic, spring and gravity.

        Gravity potential V(q) = l1 (m1 + m2) g sin(q1) + l2 m2 g sin(q1 + q2),
        so that dV/dq = G(q) of eq. (31).
        """
        p = self.params
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = self.state if x is None else x
        m11, m12, m22 = self.mass_matrix(q2)
        kin_link = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
        kin_motor = 0.5 * (p.J[0] * dth1 * dth1 + p.J[1] * dth2 * dth2)
        spring = 0.5 * (p.k_p[0] * (th1 - q1) ** 2 + p.k_p[1] * (th2 - q2) ** 2)
        grav = self._g1 * math.sin(q1) + self._g2 * math.sin(q1 + q2)
        return kin_link + kin_motor + spring + grav

    # ------------------------------------------------------------ integrator
    def step(self, t: float, h: float, tau1: float, tau2: float) -> None:
        """Advance the state from t to t + h with tau held constant (RK4, n_substeps)."""
        x = self._rk4(t, h, tau1, tau2, self.state, self.params.n_substeps)
        if not math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + x[6] + x[7]):  # inf - inf is nan too
            raise PlantDiverged(f"plant state is not finite after the step from t = {t:.6g} s (tau = {tau1!r}, {tau2!r})")
        self.state = x

    def outputs(self, t: float) -> list[float]:
        """[q1, q2, dq1, dq2, ddq1, ddq2, th1, th2, dth1, dth2, tau_j1, tau_j2] at time t."""
        x = self.state
        ddq1, ddq2 = self._accel(t, x)
        tj1, tj2 = self.joint_torque(x)
        return [x[0], x[1], x[2], x[3], ddq1, ddq2, x[4], x[5], x[6], x[7], tj1, tj2]


OUTPUT_NAMES = ("q", "dq", "ddq", "theta", "dtheta", "tau_j")


def _make_rk4(plant: CablePlant):
    """A closure that integrates ``n`` RK4 sub-steps over [t, t + h].

    It is the same right-hand side as :meth:`CablePlant.derivatives`, written
    out with every constant bound to a local name: this loop is the hot path of
    a run (4 sub-steps x 4 stages = 16 evaluations per 1 ms step), and the
    attribute look-ups would otherwise cost more than the arithmetic.
    ``tests/plant`` checks that both agree to rounding.
    """
    p = plant.params
    A, B, C, g1, g2 = plant._A, plant._B, plant._C, plant._g1, plant._g2
    kp1, kp2 = p.k_p
    kd1, kd2 = p.k_d
    fv1, fv2 = p.F_v
    fc1, fc2 = p.F_c
    dm1, dm2 = p.D_m
    ij1, ij2 = 1.0 / p.J[0], 1.0 / p.J[1]
    amp, omega = p.tau_d_amplitude, p.tau_d_frequency
    sin, cos = math.sin, math.cos

    B2 = 2.0 * B

    def f(td, q1, q2, dq1, dq2, th1, th2, dth1, dth2, tau1, tau2):
        """Accelerations (ddq1, ddq2, ddth1, ddth2); td is the disturbance at the stage time."""
        s2 = sin(q2)
        c2 = cos(q2)
        c12 = cos(q1 + q2)
        m11 = A + B2 * c2
        m12 = C + B * c2
        tj1 = kp1 * (th1 - q1) + kd1 * (dth1 - dq1)
        tj2 = kp2 * (th2 - q2) + kd2 * (dth2 - dq2)
        bs2 = B * s2
        gc12 = g2 * c12
        f1 = fv1 * dq1 + (fc1 if dq1 > 0.0 else (-fc1 if dq1 < 0.0 else 0.0))
        f2 = fv2 * dq2 + (fc2 if dq2 > 0.0 else (-fc2 if dq2 < 0.0 else 0.0))
        r1 = tj1 + bs2 * (dq2 * dq2 + 2.0 * dq1 * dq2) - (gc12 + g1 * cos(q1)) - f1 - td
        r2 = tj2 - bs2 * dq1 * dq1 - gc12 - f2 - td
        det = m11 * C - m12 * m12
        return ((C * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det,
                (tau1 - dm1 * dth1 - tj1) * ij1, (tau2 - dm2 * dth2 - tj2) * ij2)

    def accel(t, x):
        """Exact link acceleration ddq at state x and time t (independent of the motor torque)."""
        return f(amp * sin(omega * t), *x, 0.0, 0.0)[:2]

    def rk4(t, h, tau1, tau2, x, n):
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        dt = h / n
        hd = 0.5 * dt
        s6 = dt / 6.0
        td1 = amp * sin(omega * t)
        for j in range(n):
            t0 = t + j * dt
            td0 = td1  # the disturbance at t0 (the previous sub-step's end)
            tdm = amp * sin(omega * (t0 + hd))
            td1 = amp * sin(omega * (t0 + dt))
            a1, a2, a3, a4 = f(td0, q1, q2, dq1, dq2, th1, th2, dth1, dth2, tau1, tau2)
            # stage 2: x + dt/2 k1 (velocities of k1 are the state's own)
            v1, v2, v3, v4 = dq1 + hd * a1, dq2 + hd * a2, dth1 + hd * a3, dth2 + hd * a4
            b1, b2, b3, b4 = f(tdm, q1 + hd * dq1, q2 + hd * dq2, v1, v2,
                               th1 + hd * dth1, th2 + hd * dth2, v3, v4, tau1, tau2)
            w1, w2, w3, w4 = dq1 + hd * b1, dq2 + hd * b2, dth1 + hd * b3, dth2 + hd * b4
            c1_, c2_, c3_, c4_ = f(tdm, q1 + hd * v1, q2 + hd * v2, w1, w2,
                                   th1 + hd * v3, th2 + hd * v4, w3, w4, tau1, tau2)
            z1, z2, z3, z4 = dq1 + dt * c1_, dq2 + dt * c2_, dth1 + dt * c3_, dth2 + dt * c4_
            d1, d2, d3, d4 = f(td1, q1 + dt * w1, q2 + dt * w2, z1, z2,
                               th1 + dt * w3, th2 + dt * w4, z3, z4, tau1, tau2)
            q1 += s6 * (dq1 + 2.0 * v1 + 2.0 * w1 + z1)
            q2 += s6 * (dq2 + 2.0 * v2 + 2.0 * w2 + z2)
            th1 += s6 * (dth1 + 2.0 * v3 + 2.0 * w3 + z3)
            th2 += s6 * (dth2 + 2.0 * v4 + 2.0 * w4 + z4)
            dq1 += s6 * (a1 + 2.0 * b1 + 2.0 * c1_ + d1)
            dq2 += s6 * (a2 + 2.0 * b2 + 2.0 * c2_ + d2)
            dth1 += s6 * (a3 + 2.0 * b3 + 2.0 * c3_ + d3)
            dth2 += s6 * (a4 + 2.0 * b4 + 2.0 * c4_ + d4)
        return [q1, q2, dq1, dq2, th1, th2, dth1, dth2]

    return rk4, accel
