"""The plant's fast form: right-hand side and stick-slip RK4 integrator over plain floats (FMI-free).

The model is eqs. (1)-(3), (29)-(32), as :class:`plant_fmu.dynamics.CablePlantModel` writes
it readably; here it is written once more for speed, with the constants in one tuple
``P`` (:func:`constants`) and the state a tuple of 8 floats ``(q1, q2, dq1, dq2, th1, th2,
dth1, dth2)`` (rad, rad/s). :func:`step` is what the FMU calls once per communication
step. The stick-slip method is described in docs/plant.md.

These functions run as they are in Python, and ``master.builder.kernels`` compiles the ones
:data:`EXPORTS` names with numba when the FMUs are built (:mod:`fmu_support.compiled`):
so they use only floats, integers, tuples of floats and numpy arrays, and import nothing
from the project. Their annotations are never evaluated: the types they name exist for
type checkers only.
"""
from __future__ import annotations

import math
from math import cos, sin
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence
    from typing import TypeAlias

    import numpy as np
    from numpy.typing import NDArray

    #: the 22 constants of :func:`constants`
    Constants: TypeAlias = tuple[float, ...]
    #: the constants as :func:`step` and :func:`outputs` take them: the tuple, or a float64 array (compiled form)
    Vector: TypeAlias = Sequence[float] | NDArray[np.float64]
    #: a state (q1, q2, dq1, dq2, th1, th2, dth1, dth2), rad, rad/s
    State: TypeAlias = tuple[float, ...]
    #: the right-hand side (ddq1, ddq2, ddth1, ddth2, F1, F2) of :func:`rhs`
    Rhs: TypeAlias = tuple[float, float, float, float, float, float]

#: friction events resolved per sub-step before the first-order fallback
MAX_EVENTS = 12
#: a stuck joint within this fraction of F_c (or above) at a release candidate is released
RELEASE_RTOL = 1e-9
#: the largest |q|, |dq|, |theta|, |dtheta| (rad, rad/s) a step may reach: beyond it the plant has diverged
MAX_STATE = 1e9
#: allowed friction modes of a joint, as bits: slipping backwards, stuck, slipping forwards
BACK, STUCK, FORWARD = 1, 2, 4

EXPORTS = {
    "step": "i8(f8[::1], f8, f8, f8, f8, i8, i8[::1], f8[::1])",
    "outputs": "void(f8[::1], f8, f8[::1])",
}


def constants(m1: float, m2: float, l1: float, l2: float, F_v: Sequence[float], F_c: Sequence[float], g: float,
              J: Sequence[float], D_m: Sequence[float], k_p: Sequence[float], k_d: Sequence[float],
              tau_d_amplitude: float, tau_d_frequency: float) -> Constants:
    """The model's constants P, in the order :func:`rhs` unpacks them (a tuple; :func:`step` and
    :func:`outputs` also take them as a float64 array, which the compiled form unpacks faster)."""
    fc1, fc2 = float(F_c[0]), float(F_c[1])
    return (l2 * l2 * m2 + l1 * l1 * (m1 + m2),  # A: M11 = A + 2 B cos q2 (29)
            l1 * l2 * m2,  # B
            l2 * l2 * m2,  # C: M22; M12 = C + B cos q2
            2.0 * (l1 * l2 * m2),  # B2
            l1 * (m1 + m2) * g, l2 * m2 * g,  # g1, g2 (31)
            float(k_p[0]), float(k_p[1]), float(k_d[0]), float(k_d[1]),
            float(F_v[0]), float(F_v[1]), fc1, fc2,
            float(D_m[0]), float(D_m[1]), 1.0 / J[0], 1.0 / J[1],
            float(tau_d_amplitude), float(tau_d_frequency),
            RELEASE_RTOL * fc1, RELEASE_RTOL * fc2)


def rhs(P: Constants, td: float, q1: float, q2: float, dq1: float, dq2: float, th1: float, th2: float, dth1: float,
        dth2: float, tau1: float, tau2: float, s1: float, s2: float) -> Rhs:
    """The right-hand side in given friction modes at disturbance td: ``(ddq1, ddq2, ddth1, ddth2, F1, F2)``.

    s_i = +-1.0: joint i slips, friction F_v dq_i + F_c s_i (smooth in the state for fixed
    s_i). s_i = 0.0: joint i is stuck (its dq_i must be 0), ddq_i = 0 and F_i is the friction
    torque that holds it, from eq. (2) with the other joint free; F_i of a slipping joint is 0.0.
    """
    A, B, C, B2, g1, g2, kp1, kp2, kd1, kd2, fv1, fv2, fc1, fc2, dm1, dm2, ij1, ij2, _, _, _, _ = P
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


def rhs_at(P: Constants, td: float, x: State, tau1: float, tau2: float, s1: float, s2: float) -> Rhs:
    """:func:`rhs` at the state tuple x."""
    return rhs(P, td, x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], tau1, tau2, s1, s2)


def disturbance(P: Constants, t: float) -> float:
    """tau_d at time t (N.m)."""
    return P[18] * sin(P[19] * t)


def _single(mask: int) -> bool:
    return mask == BACK or mask == STUCK or mask == FORWARD


def _mode_of(bit: int) -> float:
    return -1.0 if bit == BACK else (0.0 if bit == STUCK else 1.0)


def _bit(s: float) -> int:
    return BACK if s < 0.0 else (STUCK if s == 0.0 else FORWARD)


def enumerate_modes(P: Constants, td: float, x: State, tau1: float, tau2: float, mask1: int,
                    mask2: int) -> tuple[float, float, Rhs]:
    """The Coulomb-consistent pair among the allowed modes (bit masks), least violation first found."""
    fc1, fc2 = P[12], P[13]
    found = False
    best_v, best1, best2 = 0.0, 0.0, 0.0
    best_k = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for b1 in (BACK, STUCK, FORWARD):
        if not mask1 & b1:
            continue
        s1 = _mode_of(b1)
        for b2 in (BACK, STUCK, FORWARD):
            if not mask2 & b2:
                continue
            s2 = _mode_of(b2)
            k = rhs_at(P, td, x, tau1, tau2, s1, s2)
            viol = -math.inf
            if not _single(mask1):
                viol = max(viol, abs(k[4]) - fc1 if s1 == 0.0 else -s1 * k[0])
            if not _single(mask2):
                viol = max(viol, abs(k[5]) - fc2 if s2 == 0.0 else -s2 * k[1])
            if not found or viol < best_v:
                found = True
                best_v, best1, best2, best_k = viol, s1, s2, k
    return best1, best2, best_k


def decide(P: Constants, td: float, x: State, tau1: float, tau2: float, force1: float,
           force2: float) -> tuple[float, float, Rhs]:
    """Modes at state x and the right-hand side in them: (s1, s2, rhs values).

    A joint with dq != 0 slips with sign(dq). A joint at dq = 0 sticks if the friction
    that holds it is within F_c and slips in the direction of the net torque otherwise;
    force_i = 1.0 means joint i is being released (no stick).
    """
    fc1, fc2 = P[12], P[13]
    dq1, dq2 = x[2], x[3]
    s1 = 1.0 if dq1 > 0.0 else (-1.0 if dq1 < 0.0 else (1.0 if fc1 == 0.0 else 0.0))
    s2 = 1.0 if dq2 > 0.0 else (-1.0 if dq2 < 0.0 else (1.0 if fc2 == 0.0 else 0.0))
    if force1 or force2:
        m1 = BACK | FORWARD if force1 else (BACK | STUCK | FORWARD if s1 == 0.0 else _bit(s1))
        m2 = BACK | FORWARD if force2 else (BACK | STUCK | FORWARD if s2 == 0.0 else _bit(s2))
        if _single(m1) or _single(m2):  # one free joint: the direction of its net torque
            k = rhs_at(P, td, x, tau1, tau2, 0.0 if force1 else s1, 0.0 if force2 else s2)
            if force1:
                s1 = 1.0 if k[4] > 0.0 else -1.0
                m1 = _bit(s1)
            if force2:
                s2 = 1.0 if k[5] > 0.0 else -1.0
                m2 = _bit(s2)
            if _single(m1) and _single(m2):
                return s1, s2, rhs_at(P, td, x, tau1, tau2, s1, s2)
        return enumerate_modes(P, td, x, tau1, tau2, m1, m2)
    k = rhs_at(P, td, x, tau1, tau2, s1, s2)
    if s1 and s2:
        return s1, s2, k
    if s1:  # joint 2 at zero
        if abs(k[5]) <= fc2:
            return s1, 0.0, k
        s2 = 1.0 if k[5] > 0.0 else -1.0
        return s1, s2, rhs_at(P, td, x, tau1, tau2, s1, s2)
    if s2:  # joint 1 at zero
        if abs(k[4]) <= fc1:
            return 0.0, s2, k
        s1 = 1.0 if k[4] > 0.0 else -1.0
        return s1, s2, rhs_at(P, td, x, tau1, tau2, s1, s2)
    if abs(k[4]) <= fc1 and abs(k[5]) <= fc2:  # both at zero and held
        return 0.0, 0.0, k
    all_modes = BACK | STUCK | FORWARD
    return enumerate_modes(P, td, x, tau1, tau2, all_modes, all_modes)


def segment(P: Constants, L: float, x: State, tau1: float, tau2: float, s1: float, s2: float, k: Rhs, tdm: float,
            tde: float) -> tuple[State, bool]:
    """One RK4 step of length L from x in fixed modes; k = rhs at x, tdm / tde the disturbance
    at the middle / end. Returns (x at the end, smooth): smooth when every stage velocity and
    the end velocity of each joint is nonzero with the sign s_i."""
    q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
    hd = 0.5 * L
    s6 = L / 6.0
    a1, a2, a3, a4 = k[0], k[1], k[2], k[3]
    v1, v2, v3, v4 = dq1 + hd * a1, dq2 + hd * a2, dth1 + hd * a3, dth2 + hd * a4
    b1, b2, b3, b4, _, _ = rhs(P, tdm, q1 + hd * dq1, q2 + hd * dq2, v1, v2,
                               th1 + hd * dth1, th2 + hd * dth2, v3, v4, tau1, tau2, s1, s2)
    w1, w2, w3, w4 = dq1 + hd * b1, dq2 + hd * b2, dth1 + hd * b3, dth2 + hd * b4
    c1, c2, c3, c4, _, _ = rhs(P, tdm, q1 + hd * v1, q2 + hd * v2, w1, w2,
                               th1 + hd * v3, th2 + hd * v4, w3, w4, tau1, tau2, s1, s2)
    z1, z2, z3, z4 = dq1 + L * c1, dq2 + L * c2, dth1 + L * c3, dth2 + L * c4
    d1, d2, d3, d4, _, _ = rhs(P, tde, q1 + L * w1, q2 + L * w2, z1, z2,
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


def held(P: Constants, td: float, x: State, tau1: float, tau2: float, s1: float, s2: float, k: Rhs, hold1: bool,
         hold2: bool) -> tuple[float, float, Rhs]:
    """Modes with the held joints forced stuck (their dq set to 0 beforehand)."""
    if (hold1 and s1) or (hold2 and s2):
        if hold1:
            s1 = 0.0
        if hold2:
            s2 = 0.0
        k = rhs_at(P, td, x, tau1, tau2, s1, s2)
    return s1, s2, k


def substep_events(P: Constants, t0: float, t1: float, td0: float, td1: float, x: State, tau1: float, tau2: float,
                   cached: bool, s1: float, s2: float, k: Rhs,
                   stats: NDArray[np.int64]) -> tuple[State, bool, float, float, Rhs]:
    """Integrate [t0, t1] resolving stops and releases.

    ``cached``: (s1, s2, k) are the modes and right-hand side at x from the previous
    sub-step. Returns (x, cached, s1, s2, k) at t1, cached False after a fallback.
    ``stats`` counts event-path sub-steps, stops, releases and fallbacks.
    """
    fc1, fc2, amp, omega, tol1, tol2 = P[12], P[13], P[18], P[19], P[20], P[21]
    stats[0] += 1
    t = t0
    if cached:
        dq1, dq2 = x[2], x[3]
        # the cached modes still hold: slip with the velocity's sign, or stuck within F_c
        cached = (((s1 * dq1 > 0.0) if s1 else (dq1 == 0.0 and abs(k[4]) <= fc1))
                  and ((s2 * dq2 > 0.0) if s2 else (dq2 == 0.0 and abs(k[5]) <= fc2)))
    if not cached:
        s1, s2, k = decide(P, td0, x, tau1, tau2, 0.0, 0.0)
    hold1 = hold2 = False  # joint held stuck to the end of the sub-step (no forward excursion)
    has1 = has2 = False  # a last point (t, |F|) below F_c of a release search exists
    pt1 = pF1 = pt2 = pF2 = 0.0
    tda = td0  # disturbance at t
    for _ in range(MAX_EVENTS):
        L = t1 - t
        if L <= 0.0:
            return x, True, s1, s2, k
        tdm = amp * sin(omega * (t + 0.5 * L))
        xb = segment(P, L, x, tau1, tau2, s1, s2, k, tdm, td1)[0]
        kb = rhs_at(P, td1, xb, tau1, tau2, s1, s2)
        if (((s1 * xb[2] >= 0.0) if s1 else (abs(kb[4]) <= fc1))
                and ((s2 * xb[3] >= 0.0) if s2 else (abs(kb[5]) <= fc2))):
            return xb, True, s1, s2, kb  # no event (the common case of a stuck joint)
        # the earliest event in (t, t1]
        ev, th = 0, L
        for i in range(2):
            si = s1 if i == 0 else s2
            fc = fc1 if i == 0 else fc2
            if fc == 0.0:
                continue
            if si:
                vb = xb[2 + i]
                if si * vb < 0.0:  # stopped inside
                    u = hermite_root(si, x[2 + i], k[i], vb, kb[i], L)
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
                    has, pt, pF = (has1, pt1, pF1) if i == 0 else (has2, pt2, pF2)
                    if has and Fa > pF:  # secant through the last two points
                        thi = (fc - Fa) * (t - pt) / (Fa - pF)
                    else:
                        thi = L * (fc - Fa) / (Fb - Fa)
                    thi = min(max(thi, 0.0), L)
                    if thi < th or ev == 0:
                        ev, th = 3 + i, thi
        if ev == 0:
            return xb, True, s1, s2, kb
        if ev == -1:  # re-decide at t with the hold
            s1, s2, k = held(P, tda, x, tau1, tau2, s1, s2, k, hold1, hold2)
            stats[3] += 1
            continue
        te = t + th
        tde = amp * sin(omega * te)
        xe = segment(P, th, x, tau1, tau2, s1, s2, k, amp * sin(omega * (t + 0.5 * th)), tde)[0]
        ke = rhs_at(P, tde, xe, tau1, tau2, s1, s2)
        if ev <= 2:  # stop of joint ev - 1: Newton shift onto dq = 0
            i = ev - 1
            stats[1] += 1
            acc = ke[i]
            delta = -xe[2 + i] / acc if acc != 0.0 else 0.0
            if te + delta > t1:
                delta = t1 - te
            elif te + delta < t:
                delta = t - te
            n1, n2 = xe[2] + delta * ke[0], xe[3] + delta * ke[1]
            if i == 0:
                n1 = 0.0
            else:
                n2 = 0.0
            te = min(te + delta, t1)
            # the other joint stopping at the same instant (within the shift)
            if s1 and i == 1 and s1 * n1 <= 0.0 and fc1:
                n1 = 0.0
            if s2 and i == 0 and s2 * n2 <= 0.0 and fc2:
                n2 = 0.0
            x = (xe[0] + delta * xe[2], xe[1] + delta * xe[3], n1, n2,
                 xe[4] + delta * xe[6], xe[5] + delta * xe[7], xe[6] + delta * ke[2], xe[7] + delta * ke[3])
            tde = amp * sin(omega * te)
            t, tda = te, tde
            s1, s2, k = decide(P, tde, x, tau1, tau2, 0.0, 0.0)
            if hold1 or hold2:
                s1, s2, k = held(P, tde, x, tau1, tau2, s1, s2, k, hold1, hold2)
            has1 = has2 = False
        else:  # release candidate of joint ev - 3
            i = ev - 3
            Fe = abs(ke[4 + i])
            t, x, tda = te, xe, tde
            if Fe >= (fc1 - tol1 if i == 0 else fc2 - tol2):
                stats[2] += 1
                s1, s2, k = decide(P, tde, x, tau1, tau2, 1.0 if i == 0 else 0.0, 1.0 if i == 1 else 0.0)
                if hold1 or hold2:
                    s1, s2, k = held(P, tde, x, tau1, tau2, s1, s2, k, hold1, hold2)
                has1 = has2 = False
            else:  # still held: same modes, go on searching from here
                k = ke
                if i == 0:
                    has1, pt1, pF1 = True, te, Fe
                else:
                    has2, pt2, pF2 = True, te, Fe
    # fallback: fixed modes to t1, a velocity that crossed zero clamped to 0
    stats[3] += 1
    L = t1 - t
    if L <= 0.0:
        return x, True, s1, s2, k
    xb = segment(P, L, x, tau1, tau2, s1, s2, k, amp * sin(omega * (t + 0.5 * L)), td1)[0]
    v1 = 0.0 if s1 * xb[2] < 0.0 else xb[2]
    v2 = 0.0 if s2 * xb[3] < 0.0 else xb[3]
    return (xb[0], xb[1], v1, v2, xb[4], xb[5], xb[6], xb[7]), False, s1, s2, k


def rk4(P: Constants, t: float, h: float, tau1: float, tau2: float, x: State, n: int,
        stats: NDArray[np.int64]) -> State:
    """The state after [t, t + h] in n equal RK4 sub-steps, tau held, stick-slip friction."""
    amp, omega = P[18], P[19]
    dt = h / n
    hd = 0.5 * dt
    td1 = amp * sin(omega * t)
    cached, s1, s2, k = False, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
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
            k = rhs(P, td0, q1, q2, dq1, dq2, th1, th2, dth1, dth2, tau1, tau2, s1, s2)
            xe, smooth = segment(P, dt, x, tau1, tau2, s1, s2, k, tdm, td1)
            if smooth:
                x, cached = xe, False
                continue
            cached = True
        x, cached, s1, s2, k = substep_events(P, t0, t0 + dt, td0, td1, x, tau1, tau2, cached, s1, s2, k, stats)
    return x


def modes(P: Constants, t: float, x: State) -> tuple[float, float]:
    """Friction modes (s1, s2) at state x, time t: +-1.0 slipping, 0.0 stuck."""
    s1, s2, _ = decide(P, disturbance(P, t), x, 0.0, 0.0, 0.0, 0.0)
    return s1, s2


def accel(P: Constants, t: float, x: State) -> tuple[float, float]:
    """Link acceleration ddq at state x and time t (the stick-slip one; independent of the motor torque)."""
    td = disturbance(P, t)
    dq1, dq2 = x[2], x[3]
    if dq1 != 0.0 and dq2 != 0.0:
        k = rhs_at(P, td, x, 0.0, 0.0, 1.0 if dq1 > 0.0 else -1.0, 1.0 if dq2 > 0.0 else -1.0)
    else:
        k = decide(P, td, x, 0.0, 0.0, 0.0, 0.0)[2]
    return k[0], k[1]


def as_tuple(P: Vector) -> Constants:
    """The constants P (a tuple or an array) as the tuple the other functions take."""
    return (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12], P[13], P[14], P[15],
            P[16], P[17], P[18], P[19], P[20], P[21])


#: the layout of the buffer of :func:`step` and :func:`outputs` (28 floats)
OUTPUTS, STATE, REJECTED = 0, 12, 20


def state_of(buf: NDArray[np.float64]) -> State:
    """The state tuple stored at buf[STATE:STATE + 8]."""
    return (float(buf[12]), float(buf[13]), float(buf[14]), float(buf[15]),
            float(buf[16]), float(buf[17]), float(buf[18]), float(buf[19]))


def outputs(P: Vector, t: float, buf: NDArray[np.float64]) -> None:
    """buf[0:12] = [q1, q2, dq1, dq2, ddq1, ddq2, th1, th2, dth1, dth2, tau_j1, tau_j2] at the state in buf, time t."""
    P = as_tuple(P)
    x = state_of(buf)
    ddq1, ddq2 = accel(P, t, x)
    buf[0], buf[1], buf[2], buf[3], buf[4], buf[5] = x[0], x[1], x[2], x[3], ddq1, ddq2
    buf[6], buf[7], buf[8], buf[9] = x[4], x[5], x[6], x[7]
    buf[10] = P[6] * (x[4] - x[0]) + P[8] * (x[6] - x[2])  # tau_j (3)
    buf[11] = P[7] * (x[5] - x[1]) + P[9] * (x[7] - x[3])


def step(P: Vector, t: float, h: float, tau1: float, tau2: float, n: int, stats: NDArray[np.int64],
         buf: NDArray[np.float64]) -> int:
    """One communication step of the state in buf[12:20] from t to t + h, tau held; buf[0:12] the outputs at t + h.

    Returns 0, or 1 when the new state is not finite or beyond MAX_STATE (the plant
    diverged): then the state in buf is unchanged and buf[20:28] holds the rejected one.
    """
    P = as_tuple(P)
    xn = rk4(P, t, h, tau1, tau2, state_of(buf), n, stats)
    bounded = True
    for j in range(8):
        if not abs(xn[j]) <= MAX_STATE:  # also false for nan
            bounded = False
    if not bounded:
        for j in range(8):
            buf[20 + j] = xn[j]
        return 1
    for j in range(8):
        buf[12 + j] = xn[j]
    outputs(P, t + h, buf)
    return 0


def hermite_root(s: float, v0: float, a0: float, v1: float, a1: float, L: float) -> float:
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
