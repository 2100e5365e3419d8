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

Integration
-----------
The classical 4th-order Runge-Kutta method with ``n_substeps`` equal sub-steps
per communication step, the motor torque held constant over the step
(zero-order hold) and the disturbance evaluated at the stage times.

Coulomb friction (ambiguity 9) is treated as a set-valued law (Filippov /
Karnopp stick-slip), per joint, with friction events resolved inside the
sub-steps:

* Modes. Joint i *slips* with s_i = +-1 (friction F_v dq_i + F_c_i s_i, s_i held
  fixed for a whole RK4 stage sequence) or is *stuck* (s_i = 0): dq_i = 0 and
  ddq_i = 0 are imposed and its friction torque is the constraint torque that
  keeps them, from the coupled eq. (2) with the other joint free:

      joint 1 stuck:  ddq2 = (r2 - f2) / M22,   F_req1 = r1 - M12 ddq2
      joint 2 stuck:  ddq1 = (r1 - f1) / M11,   F_req2 = r2 - M12 ddq1
      both stuck:     F_req = r

  where r = tau_j - C dq - G - tau_d is the non-friction torque. The stuck
  flag *is* the state: a joint is stuck exactly when its velocity is 0.0 and
  |F_req_i| <= F_c_i. Its velocity stays an exact 0.0 and its position does not
  move. There is no hidden flag: ``state`` (8 floats) is the whole state, so a
  plant whose ``state`` is set (tests replaying an FMU run, FMU state
  save/restore) continues identically.
* Mode decisions. At the start of every sub-step and at every event, each joint
  with dq_i = 0 gets the mode that satisfies Coulomb's law: stuck if
  |F_req_i| <= F_c_i, otherwise it slips in the direction of the net torque,
  s_i = sign(F_req_i) (then s_i ddq_i > 0). With both joints at zero the
  (unique, M being positive definite) consistent pair is found among the nine
  combinations. This is also the exact-zero-velocity case of sign(0) = 0: at
  dq_i = 0 a joint that is not held is slipping in the direction of the net
  torque. A joint with F_c_i = 0 never sticks and has no events.
* Fast path. A sub-step with both velocities nonzero is first integrated by the
  original RK4 arithmetic with sign(dq) at every stage. If all four stage
  velocities and the end velocity of each joint keep the sign of the start, it
  is accepted as is: that is bit for bit the former integrator, and the
  friction is smooth over it. Otherwise the sub-step is redone on the event
  path, from its start.
* Event path: RK4 with the modes held fixed (a smooth right-hand side) over the
  rest of the sub-step, then a check at its end:
  - a slipping joint whose velocity changed sign (s_i dq_i < 0) has stopped:
    the crossing is located on the cubic Hermite interpolant of dq_i (end
    values and accelerations of the segment; Newton with bisection safeguard),
    the segment is integrated again by one RK4 step to that time, a first-order
    Newton shift x += delta f(x) with delta = -dq_i / ddq_i puts it on
    dq_i = 0 (the residual is O(delta^2), delta is tiny), dq_i is set to an
    exact 0.0 and the modes are decided there;
  - a stuck joint whose |F_req| exceeds F_c_i at the end is released: the time
    of |F_req| = F_c_i is found by linear interpolation (first), then by the
    secant through the last two points, each time integrating to it; a point
    still below the limit stays stuck and the search goes on, one within
    1e-9 F_c of it (or above) releases the joint in the direction of F_req.
    A release-time error delta costs only O(delta^2) in velocity: the slip
    acceleration starts from zero.
  The earliest event of the two joints is taken, then the rest of the sub-step
  is integrated the same way. The sub-step grid itself is not moved. At most
  ``MAX_EVENTS`` events per sub-step are resolved; beyond that (never seen in
  the tests) the rest of the sub-step is integrated with fixed modes and a
  velocity that crossed zero is clamped to 0.0 (first order; counted in
  ``friction_stats``). A joint released and stopped again inside one segment
  without a forward excursion on the interpolant is held stuck to the end of
  the sub-step (also counted).
* Cost (default n_substeps = 4, measured by ``benchmarks/plant_reversal_accuracy.py``):
  a smooth 1 ms step is the former arithmetic plus eight comparisons per
  sub-step (+3 %, about 16 us); a step with a stuck joint about 1.3x (the same
  four evaluations per sub-step, the end one doubling as the next sub-step's
  first); a step containing a stop or a release about 3x.

Accuracy: the events are located far below the RK4 error, so across reversals
and stick phases the plant is 4th order like on smooth stretches (against the
event-resolving reference of ``tests/plant``: 9e-9 rad over the 5 s reversal
run at the default, where fixed-step RK4 with sign(dq) in every stage was first
order with 9e-4 rad, and a stuck link crept at ~F_c dt / M instead of resting).
Limits: events are detected from the sub-step's end values (and, on the fast
path, the stage velocities), so a release whose |F_req| exceeds F_c only
between two sub-step ends, or a velocity that touches zero and turns back
within one sub-step, would be missed; with the sub-step of 0.25 ms against the
cable's ~200 rad/s oscillation that takes a graze shorter than a sub-step.

All arithmetic is scalar Python floats: this is a 2x2 system, and numpy's
per-call overhead would dominate.
"""
from __future__ import annotations

import math

from .params import PlantParams

STATE_NAMES = ("q[1]", "q[2]", "dq[1]", "dq[2]", "theta[1]", "theta[2]", "dtheta[1]", "dtheta[2]")

#: friction events resolved per sub-step before the first-order fallback
MAX_EVENTS = 12
#: a stuck joint within this fraction of F_c (or above) at a release candidate is released
RELEASE_RTOL = 1e-9


class PlantDiverged(ArithmeticError):
    """The plant state is no longer finite."""


class CablePlantModel:
    """State, right-hand side and fixed-step integrator of the plant.

    ``state`` is the list ``[q1, q2, dq1, dq2, th1, th2, dth1, dth2]``. A joint is
    stuck (Coulomb friction holding it) when its velocity is exactly 0.0 and the
    friction needed to hold it is within F_c; see the module docstring.
    """

    def __init__(self, params: PlantParams | None = None) -> None:
        self._params = params if params is not None else PlantParams()
        p = self._params
        self._A = p.l2 * p.l2 * p.m2 + p.l1 * p.l1 * (p.m1 + p.m2)
        self._B = p.l1 * p.l2 * p.m2
        self._C = p.l2 * p.l2 * p.m2
        self._g1 = p.l1 * (p.m1 + p.m2) * p.g
        self._g2 = p.l2 * p.m2 * p.g
        self._rk4, self._accel, self._modes, self._stats = _make_rk4(self)
        self.reset()

    @property
    def params(self) -> PlantParams:
        """The parameters (read-only: the integrator's constants are bound at construction;
        make a new CablePlantModel for other parameters)."""
        return self._params

    def reset(self) -> None:
        """Initial state of the parameters; a joint with dq_0 = 0 is decided by the first step."""
        p = self.params
        self.state = [p.q_0[0], p.q_0[1], p.dq_0[0], p.dq_0[1],
                      p.theta_0[0], p.theta_0[1], p.dtheta_0[0], p.dtheta_0[1]]
        self._stats[:] = [0] * len(self._stats)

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
        """dx/dt for state x at time t with motor torque (tau1, tau2): the smooth model.

        Friction is F_v dq + F_c sign(dq) with sign(0) = 0, as eq. (32) reads; it is
        the right-hand side of the integrator wherever no velocity is zero. At an
        exact zero velocity the integrator applies the stick-slip law instead (see
        :meth:`friction_modes` and :meth:`link_acceleration`).
        """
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
        """Exact ddq at the current state and time (it does not depend on tau); 0 for a stuck joint."""
        return self._accel(t, self.state)

    def friction_modes(self, t: float, x=None) -> tuple[int, int]:
        """Friction mode per joint at state x (default: the current one) and time t.

        +1 / -1: slipping in that direction (sign of dq, or at dq = 0 the direction
        the joint breaks loose in); 0: stuck (dq = 0 and |F_req| <= F_c).
        """
        s1, s2 = self._modes(t, self.state if x is None else x)
        return int(s1), int(s2)

    @property
    def friction_stats(self) -> dict[str, int]:
        """Counters since reset(): sub-steps on the event path, events, fallbacks."""
        s = self._stats
        return {"event_path_substeps": s[0], "stops": s[1], "releases": s[2], "fallbacks": s[3]}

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
        """Advance the state from t to t + h with tau held constant (RK4, n_substeps, stick-slip)."""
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


def _make_rk4(plant: CablePlantModel):
    """Closures ``(rk4, accel, modes, stats)``: the integrator and its helpers.

    ``f`` is the same right-hand side as :meth:`CablePlantModel.derivatives`, written
    out with every constant bound to a local name: this loop is the hot path of
    a run (4 sub-steps x 4 stages = 16 evaluations per 1 ms step), and the
    attribute look-ups would otherwise cost more than the arithmetic.
    ``tests/plant`` checks that both agree to rounding. ``g`` is the right-hand
    side in given friction modes (the event path).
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
    tol1, tol2 = RELEASE_RTOL * fc1, RELEASE_RTOL * fc2
    stats = [0, 0, 0, 0]  # event-path sub-steps, stops, releases, fallbacks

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

    def g(td, q1, q2, dq1, dq2, th1, th2, dth1, dth2, tau1, tau2, s1, s2):
        """(ddq1, ddq2, ddth1, ddth2, F1, F2) in friction modes s1, s2 (+-1.0 slip, 0.0 stuck).

        A slipping joint's friction is F_v dq + F_c s (s fixed: smooth in the state);
        a stuck joint (its dq must be 0) has ddq = 0 and F = the friction torque that
        holds it. F of a slipping joint is returned as 0.0.
        """
        sn2 = sin(q2)
        c2 = cos(q2)
        c12 = cos(q1 + q2)
        m11 = A + B2 * c2
        m12 = C + B * c2
        tj1 = kp1 * (th1 - q1) + kd1 * (dth1 - dq1)
        tj2 = kp2 * (th2 - q2) + kd2 * (dth2 - dq2)
        bs2 = B * sn2
        gc12 = g2 * c12
        e1 = (tau1 - dm1 * dth1 - tj1) * ij1
        e2 = (tau2 - dm2 * dth2 - tj2) * ij2
        if s1 and s2:  # the arithmetic of f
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

    def enumerate_modes(td, x, tau1, tau2, c1, c2):
        """The Coulomb-consistent pair among the allowed modes c1 x c2 (least violation)."""
        best = None
        for s1 in c1:
            for s2 in c2:
                k = g(td, *x, tau1, tau2, s1, s2)
                viol = -math.inf
                if len(c1) > 1:
                    viol = max(viol, abs(k[4]) - fc1 if s1 == 0.0 else -s1 * k[0])
                if len(c2) > 1:
                    viol = max(viol, abs(k[5]) - fc2 if s2 == 0.0 else -s2 * k[1])
                if best is None or viol < best[0]:
                    best = (viol, s1, s2, k)
        return best[1], best[2], best[3]

    def decide(td, x, tau1, tau2, force1=0.0, force2=0.0):
        """Modes at state x and the right-hand side in them: (s1, s2, g-values).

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
                k = g(td, *x, tau1, tau2, 0.0 if force1 else s1, 0.0 if force2 else s2)
                if force1:
                    s1 = 1.0 if k[4] > 0.0 else -1.0
                    c1 = (s1,)
                if force2:
                    s2 = 1.0 if k[5] > 0.0 else -1.0
                    c2 = (s2,)
                if len(c1) == 1 and len(c2) == 1:
                    return s1, s2, g(td, *x, tau1, tau2, s1, s2)
            return enumerate_modes(td, x, tau1, tau2, c1, c2)
        k = g(td, *x, tau1, tau2, s1, s2)
        if s1 and s2:
            return s1, s2, k
        if s1:  # joint 2 at zero
            if abs(k[5]) <= fc2:
                return s1, 0.0, k
            s2 = 1.0 if k[5] > 0.0 else -1.0
            return s1, s2, g(td, *x, tau1, tau2, s1, s2)
        if s2:  # joint 1 at zero
            if abs(k[4]) <= fc1:
                return 0.0, s2, k
            s1 = 1.0 if k[4] > 0.0 else -1.0
            return s1, s2, g(td, *x, tau1, tau2, s1, s2)
        if abs(k[4]) <= fc1 and abs(k[5]) <= fc2:  # both at zero and held
            return 0.0, 0.0, k
        return enumerate_modes(td, x, tau1, tau2, (-1.0, 0.0, 1.0), (-1.0, 0.0, 1.0))

    def segment(t, L, x, tau1, tau2, s1, s2, k, tdm, tde):
        """One RK4 step of length L from (t, x) in fixed modes; k = g at (t, x)."""
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        hd = 0.5 * L
        s6 = L / 6.0
        a1, a2, a3, a4 = k[0], k[1], k[2], k[3]
        v1, v2, v3, v4 = dq1 + hd * a1, dq2 + hd * a2, dth1 + hd * a3, dth2 + hd * a4
        b1, b2, b3, b4, _, _ = g(tdm, q1 + hd * dq1, q2 + hd * dq2, v1, v2,
                                 th1 + hd * dth1, th2 + hd * dth2, v3, v4, tau1, tau2, s1, s2)
        w1, w2, w3, w4 = dq1 + hd * b1, dq2 + hd * b2, dth1 + hd * b3, dth2 + hd * b4
        c1_, c2_, c3_, c4_, _, _ = g(tdm, q1 + hd * v1, q2 + hd * v2, w1, w2,
                                     th1 + hd * v3, th2 + hd * v4, w3, w4, tau1, tau2, s1, s2)
        z1, z2, z3, z4 = dq1 + L * c1_, dq2 + L * c2_, dth1 + L * c3_, dth2 + L * c4_
        d1, d2, d3, d4, _, _ = g(tde, q1 + L * w1, q2 + L * w2, z1, z2,
                                 th1 + L * w3, th2 + L * w4, z3, z4, tau1, tau2, s1, s2)
        return (q1 + s6 * (dq1 + 2.0 * v1 + 2.0 * w1 + z1),
                q2 + s6 * (dq2 + 2.0 * v2 + 2.0 * w2 + z2),
                dq1 + s6 * (a1 + 2.0 * b1 + 2.0 * c1_ + d1),
                dq2 + s6 * (a2 + 2.0 * b2 + 2.0 * c2_ + d2),
                th1 + s6 * (dth1 + 2.0 * v3 + 2.0 * w3 + z3),
                th2 + s6 * (dth2 + 2.0 * v4 + 2.0 * w4 + z4),
                dth1 + s6 * (a3 + 2.0 * b3 + 2.0 * c3_ + d3),
                dth2 + s6 * (a4 + 2.0 * b4 + 2.0 * c4_ + d4))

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
            xb = segment(t, L, x, tau1, tau2, s1, s2, k, tdm, td1)
            kb = g(td1, *xb, tau1, tau2, s1, s2)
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
            xe = segment(t, th, x, tau1, tau2, s1, s2, k, amp * sin(omega * (t + 0.5 * th)), tde)
            ke = g(tde, *xe, tau1, tau2, s1, s2)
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
        xb = list(segment(t, L, x, tau1, tau2, s1, s2, k, amp * sin(omega * (t + 0.5 * L)), td1))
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
            k = g(td, *x, tau1, tau2, s1, s2)
        return s1, s2, k

    def modes(t, x):
        """Friction modes at state x, time t."""
        s1, s2, _ = decide(amp * sin(omega * t), tuple(x), 0.0, 0.0)
        return s1, s2

    def accel(t, x):
        """Exact link acceleration ddq at state x and time t (independent of the motor torque)."""
        if x[2] != 0.0 and x[3] != 0.0:
            return f(amp * sin(omega * t), *x, 0.0, 0.0)[:2]
        k = decide(amp * sin(omega * t), tuple(x), 0.0, 0.0)[2]
        return k[0], k[1]

    def rk4(t, h, tau1, tau2, x, n):
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        dt = h / n
        hd = 0.5 * dt
        s6 = dt / 6.0
        td1 = amp * sin(omega * t)
        cache = None
        for j in range(n):
            t0 = t + j * dt
            td0 = td1  # the disturbance at t0 (the previous sub-step's end)
            tdm = amp * sin(omega * (t0 + hd))
            td1 = amp * sin(omega * (t0 + dt))
            if dq1 != 0.0 and dq2 != 0.0:
                # f inlined four times (the calls cost a quarter of the step). The Coulomb term is
                # the start's: a sub-step whose stage velocities keep their signs is accepted below,
                # and then f's sign(dq) is this one at every stage; any other goes to the event path.
                cf1 = fc1 if dq1 > 0.0 else -fc1
                cf2 = fc2 if dq2 > 0.0 else -fc2
                s2 = sin(q2)
                c2 = cos(q2)
                m12 = C + B * c2
                tj1 = kp1 * (th1 - q1) + kd1 * (dth1 - dq1)
                tj2 = kp2 * (th2 - q2) + kd2 * (dth2 - dq2)
                bs2 = B * s2
                gc12 = g2 * cos(q1 + q2)
                r1 = tj1 + bs2 * (dq2 * dq2 + 2.0 * dq1 * dq2) - (gc12 + g1 * cos(q1)) - (fv1 * dq1 + cf1) - td0
                r2 = tj2 - bs2 * dq1 * dq1 - gc12 - (fv2 * dq2 + cf2) - td0
                m11 = A + B2 * c2
                det = m11 * C - m12 * m12
                a1 = (C * r1 - m12 * r2) / det
                a2 = (m11 * r2 - m12 * r1) / det
                a3 = (tau1 - dm1 * dth1 - tj1) * ij1
                a4 = (tau2 - dm2 * dth2 - tj2) * ij2
                # stage 2: x + dt/2 k1 (velocities of k1 are the state's own)
                v1, v2, v3, v4 = dq1 + hd * a1, dq2 + hd * a2, dth1 + hd * a3, dth2 + hd * a4
                y1, y2, y3, y4 = q1 + hd * dq1, q2 + hd * dq2, th1 + hd * dth1, th2 + hd * dth2
                s2 = sin(y2)
                c2 = cos(y2)
                m12 = C + B * c2
                tj1 = kp1 * (y3 - y1) + kd1 * (v3 - v1)
                tj2 = kp2 * (y4 - y2) + kd2 * (v4 - v2)
                bs2 = B * s2
                gc12 = g2 * cos(y1 + y2)
                r1 = tj1 + bs2 * (v2 * v2 + 2.0 * v1 * v2) - (gc12 + g1 * cos(y1)) - (fv1 * v1 + cf1) - tdm
                r2 = tj2 - bs2 * v1 * v1 - gc12 - (fv2 * v2 + cf2) - tdm
                m11 = A + B2 * c2
                det = m11 * C - m12 * m12
                b1 = (C * r1 - m12 * r2) / det
                b2 = (m11 * r2 - m12 * r1) / det
                b3 = (tau1 - dm1 * v3 - tj1) * ij1
                b4 = (tau2 - dm2 * v4 - tj2) * ij2
                w1, w2, w3, w4 = dq1 + hd * b1, dq2 + hd * b2, dth1 + hd * b3, dth2 + hd * b4
                y1, y2, y3, y4 = q1 + hd * v1, q2 + hd * v2, th1 + hd * v3, th2 + hd * v4
                s2 = sin(y2)
                c2 = cos(y2)
                m12 = C + B * c2
                tj1 = kp1 * (y3 - y1) + kd1 * (w3 - w1)
                tj2 = kp2 * (y4 - y2) + kd2 * (w4 - w2)
                bs2 = B * s2
                gc12 = g2 * cos(y1 + y2)
                r1 = tj1 + bs2 * (w2 * w2 + 2.0 * w1 * w2) - (gc12 + g1 * cos(y1)) - (fv1 * w1 + cf1) - tdm
                r2 = tj2 - bs2 * w1 * w1 - gc12 - (fv2 * w2 + cf2) - tdm
                m11 = A + B2 * c2
                det = m11 * C - m12 * m12
                c1_ = (C * r1 - m12 * r2) / det
                c2_ = (m11 * r2 - m12 * r1) / det
                c3_ = (tau1 - dm1 * w3 - tj1) * ij1
                c4_ = (tau2 - dm2 * w4 - tj2) * ij2
                z1, z2, z3, z4 = dq1 + dt * c1_, dq2 + dt * c2_, dth1 + dt * c3_, dth2 + dt * c4_
                y1, y2, y3, y4 = q1 + dt * w1, q2 + dt * w2, th1 + dt * w3, th2 + dt * w4
                s2 = sin(y2)
                c2 = cos(y2)
                m12 = C + B * c2
                tj1 = kp1 * (y3 - y1) + kd1 * (z3 - z1)
                tj2 = kp2 * (y4 - y2) + kd2 * (z4 - z2)
                bs2 = B * s2
                gc12 = g2 * cos(y1 + y2)
                r1 = tj1 + bs2 * (z2 * z2 + 2.0 * z1 * z2) - (gc12 + g1 * cos(y1)) - (fv1 * z1 + cf1) - td1
                r2 = tj2 - bs2 * z1 * z1 - gc12 - (fv2 * z2 + cf2) - td1
                m11 = A + B2 * c2
                det = m11 * C - m12 * m12
                d1 = (C * r1 - m12 * r2) / det
                d2 = (m11 * r2 - m12 * r1) / det
                d3 = (tau1 - dm1 * z3 - tj1) * ij1
                d4 = (tau2 - dm2 * z4 - tj2) * ij2
                n1 = dq1 + s6 * (a1 + 2.0 * b1 + 2.0 * c1_ + d1)
                n2 = dq2 + s6 * (a2 + 2.0 * b2 + 2.0 * c2_ + d2)
                # smooth sub-step: no stage or end velocity left the sign of the start
                if ((v1 > 0.0 and w1 > 0.0 and z1 > 0.0 and n1 > 0.0) if dq1 > 0.0
                        else (v1 < 0.0 and w1 < 0.0 and z1 < 0.0 and n1 < 0.0)) and \
                   ((v2 > 0.0 and w2 > 0.0 and z2 > 0.0 and n2 > 0.0) if dq2 > 0.0
                        else (v2 < 0.0 and w2 < 0.0 and z2 < 0.0 and n2 < 0.0)):
                    q1 += s6 * (dq1 + 2.0 * v1 + 2.0 * w1 + z1)
                    q2 += s6 * (dq2 + 2.0 * v2 + 2.0 * w2 + z2)
                    th1 += s6 * (dth1 + 2.0 * v3 + 2.0 * w3 + z3)
                    th2 += s6 * (dth2 + 2.0 * v4 + 2.0 * w4 + z4)
                    dq1 = n1
                    dq2 = n2
                    dth1 += s6 * (a3 + 2.0 * b3 + 2.0 * c3_ + d3)
                    dth2 += s6 * (a4 + 2.0 * b4 + 2.0 * c4_ + d4)
                    cache = None
                    continue
                cache = (1.0 if dq1 > 0.0 else -1.0, 1.0 if dq2 > 0.0 else -1.0, (a1, a2, a3, a4, 0.0, 0.0))
            (q1, q2, dq1, dq2, th1, th2, dth1, dth2), cache = substep_events(
                t0, t0 + dt, td0, td1, (q1, q2, dq1, dq2, th1, th2, dth1, dth2), tau1, tau2, cache)
        return [q1, q2, dq1, dq2, th1, th2, dth1, dth2]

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
