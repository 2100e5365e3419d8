"""The control laws' per-sample arithmetic: the fast form (FMI-free).

Each law's module (:mod:`.pid_fontsm`, :mod:`.pid_nftsm`, :mod:`.pid`, :mod:`.tde_smc`)
states its equations; here they are written once more as plain functions over flat
vectors, in the same arithmetic order, for speed. ``master.builder.kernels`` compiles the
functions :data:`EXPORTS` names with numba when the FMUs are built, and a law runs them
through :func:`fmu_support.compiled.load` (its ``fast``): compiled where the extension
fits the host, else as they are, in Python. So they use only floats, integers, tuples of
floats and numpy arrays, and this module imports nothing from the project.

The vectors of a law:

- ``p``, its parameters, as its ``*_parameters`` function orders them;
- ``s``, its committed state (the memory up to t_{k-1}), as ``*_state`` orders it;
- ``q``, the pending state: ``*_evaluate`` writes there the state after sample k, and the
  law's ``commit()`` makes it the committed one (it swaps ``s`` and ``q``);
- ``x``, the 14 inputs in :data:`controller_fmu.base.INPUT_NAMES` order (qd1, qd2, dqd1,
  dqd2, ...; a tuple in the compiled form);
- the outputs, which ``*_evaluate`` returns as a tuple in the law's ``output_names()`` order.

``p``, ``s``, ``q`` and the Grunwald-Letnikov past parts are float64 arrays for the
compiled form and lists of floats for the Python form (Python computes several times
faster on floats than on numpy scalars). Per-joint blocks of ``p`` and ``s`` come first,
joint 1's then joint 2's, and a law's scalars follow them (the layouts below).

The Grunwald-Letnikov past part (:mod:`.fractional`) is a dot product of about a thousand
weights with the ring buffer, per channel: :func:`gl_push` computes it in one pass over
the buffer with an accumulator per channel (the compiled form), :func:`gl_push_numpy` with
numpy, one ``np.dot`` per run of channels of equal order (the Python form). The two sum in
different orders and agree to rounding, about sqrt(M) u sum_j |w_j f_j| for M terms
(u = 2^-53); everything else is the same arithmetic in both forms, bit for bit.

The compiled functions do not check their arguments: a list for an array, a tuple of
another length or another dtype crashes the process. The laws pass only the vectors they
built and a checked tuple of the inputs (:func:`controller_fmu.base.input_tuple`).
The annotations are never evaluated: the types they name exist for type checkers only.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import MutableSequence, Sequence
    from typing import TypeAlias

    from numpy.typing import NDArray

    #: a vector the function reads: a float64 array (the compiled form) or a list or tuple of floats (the Python form)
    Vector: TypeAlias = Sequence[float] | NDArray[np.float64]
    #: a vector the function writes: a float64 array or a list of floats
    MutableVector: TypeAlias = MutableSequence[float] | NDArray[np.float64]
    #: a parameter's values per joint, (joint 1, joint 2)
    PerJoint: TypeAlias = Sequence[float]

EXPORTS = {
    "pid_fontsm_evaluate": "UniTuple(f8, 12)(f8[::1], f8[::1], f8[::1], f8[::1], UniTuple(f8, 14))",
    "pid_nftsm_evaluate": "UniTuple(f8, 16)(f8[::1], f8[::1], f8[::1], UniTuple(f8, 14))",
    "pid_evaluate": "UniTuple(f8, 4)(f8[::1], f8[::1], f8[::1], UniTuple(f8, 14))",
    "tde_smc_evaluate": "UniTuple(f8, 8)(f8[::1], UniTuple(f8, 14))",
    "gl_push": "i8(f8[:, ::1], f8[:, ::1], i8, f8[::1], f8[::1])",
}


# ---------------------------------------------------------------- Grunwald-Letnikov past part

def gl_push(w: NDArray[np.float64], buf: NDArray[np.float64], pos: int, f: Vector, past: MutableVector) -> int:
    """Store the samples f[0:C] as the ring's newest row and set past[c] to the past part of the next output.

    ``w`` (M, C): the pre-scaled past weights h^-alpha_c w_j, j = 1..M; ``buf`` (2M, C): the
    doubled ring buffer, whose rows pos..pos+M-1 are the last M samples, newest first;
    returns the new pos. past[c] = sum_j w[j, c] buf[pos + j, c], in one pass over the rows
    with an accumulator per channel (four channels at a time).
    """
    m = w.shape[0]
    nch = w.shape[1]
    if m == 0:
        return pos
    pos = pos - 1 if pos > 0 else m - 1
    for c in range(nch):
        buf[pos, c] = f[c]
        buf[pos + m, c] = f[c]
    win = buf[pos:pos + m]
    c = 0
    while c + 4 <= nch:
        a0 = a1 = a2 = a3 = 0.0
        for j in range(m):
            a0 += w[j, c] * win[j, c]
            a1 += w[j, c + 1] * win[j, c + 1]
            a2 += w[j, c + 2] * win[j, c + 2]
            a3 += w[j, c + 3] * win[j, c + 3]
        past[c] = a0
        past[c + 1] = a1
        past[c + 2] = a2
        past[c + 3] = a3
        c += 4
    while c < nch:
        a0 = 0.0
        for j in range(m):
            a0 += w[j, c] * win[j, c]
        past[c] = a0
        c += 1
    return pos


def gl_push_numpy(runs: Sequence[tuple[int, int, NDArray[np.float64], NDArray[np.float64]]], pos: int, f: Vector,
                  past: MutableVector) -> int:
    """:func:`gl_push` with numpy, for the Python form; ``runs``: (a, b, w (M,), buf (2M, b - a)) per run of
    channels a..b-1 of equal order, each run in a ring of its own (np.dot is fast on contiguous rows)."""
    m = runs[0][2].shape[0]
    if m == 0:
        return pos
    pos = pos - 1 if pos > 0 else m - 1
    for a, b, w, buf in runs:
        buf[pos:pos + 2 * m:m] = f[a:b]  # rows pos and pos + m (the doubled copy)
        past[a:b] = np.dot(w, buf[pos:pos + m]).tolist()
    return pos


# ---------------------------------------------------------------- adaptive law (12)

def adaptive_rate(k_hat: float, s2: float, eta: float, Phi: float, Delta: float, k_min: float, k_max: float) -> float:
    """d/dt k_hat of eq. (12) at (k_hat, s2); values outside the bounds count as at the nearest bound."""
    a = abs(s2)
    if k_hat >= k_max:
        return -eta * a
    if k_hat <= k_min:
        return eta * a
    if a >= Phi:
        return eta * a
    return -1.0 / (eta * a + Delta)


def adaptive_update(k_hat: float, s2: float, eta: float, Phi: float, Delta: float, k_min: float, k_max: float,
                    h: float) -> float:
    """k_hat one sample of period h later: forward Euler of eq. (12), clipped to [k_min, k_max]."""
    k = k_hat + h * adaptive_rate(k_hat, s2, eta, Phi, Delta, k_min, k_max)
    if k >= k_max:
        return k_max
    if k <= k_min:
        return k_min
    return k


# ---------------------------------------------------------------- PID-FONTSM, eqs. (6)-(16)

#: parameters per joint: a_1, a_2, c_1, c_2, K_p, K_i, K_d, k_bar_1, M_bar, eta, Phi, Delta, k_1min, k_1max,
#: h^-b_1, h^-(b_2-1); then h
FONTSM_N = 16
FONTSM_H = 2 * FONTSM_N
#: state: sig(e)^c_1 of both joints, sig(e)^c_2 of both joints (the Grunwald-Letnikov channels, pushed at
#: commit); per joint y1, y2, s1, int s1, int (k_hat + k_bar_1) sign(s2), k_hat, from FONTSM_G; then k
FONTSM_G = 4
FONTSM_K = FONTSM_G + 2 * 6


def pid_fontsm_parameters(a_1: PerJoint, a_2: PerJoint, c_1: PerJoint, c_2: PerJoint, K_p: PerJoint, K_i: PerJoint,
                          K_d: PerJoint, k_bar_1: PerJoint, M_bar: PerJoint, eta: PerJoint, Phi: PerJoint,
                          Delta: PerJoint, k_1_min: PerJoint, k_1_max: PerJoint, c0_1: PerJoint, c0_2: PerJoint,
                          h: float) -> tuple[float, ...]:
    """p of :func:`pid_fontsm_evaluate` from the per-joint pairs; c0_1 = h^-b_1 and c0_2 = h^-(b_2-1)."""
    p = []
    for i in range(2):
        p += [a_1[i], a_2[i], c_1[i], c_2[i], K_p[i], K_i[i], K_d[i], k_bar_1[i], M_bar[i], eta[i], Phi[i],
              Delta[i], k_1_min[i], k_1_max[i], c0_1[i], c0_2[i]]
    return tuple(float(v) for v in p + [h])


def pid_fontsm_state(k_1_min: PerJoint) -> tuple[float, ...]:
    """s at t = 0: empty memory, k_hat = k_1min."""
    joint = [[0.0] * 5 + [float(k_1_min[i])] for i in range(2)]
    return tuple([0.0] * FONTSM_G + joint[0] + joint[1] + [0.0])


def pid_fontsm_evaluate(p: Vector, s: Vector, q: MutableVector, past: Vector, x: Sequence[float]) -> tuple[float, ...]:
    """Outputs (tau, u, s1, s2, k_hat, H_hat per joint) of eqs. (6), (8), (12), (13), (15), (16); writes q.

    ``past``: the past parts of the four Grunwald-Letnikov channels of ``s[0:4]``.
    """
    qd1, qd2, dqd1, dqd2, ddqd1, ddqd2, q1, q2, dq1, dq2, taul1, taul2, ddql1, ddql2 = x
    h = p[FONTSM_H]
    started = s[FONTSM_K] > 0.0
    o1 = FONTSM_G
    o2 = FONTSM_G + 6
    g1_1, g2_1, tau1, u1, s1_1, s2_1, k1, H1 = _pid_fontsm_joint(
        p[0:FONTSM_N], s[o1:o2], q, o1, past[0], past[2], qd1 - q1, dqd1 - dq1, ddqd1, taul1, ddql1, h, started)
    g1_2, g2_2, tau2, u2, s1_2, s2_2, k2, H2 = _pid_fontsm_joint(
        p[FONTSM_N:2 * FONTSM_N], s[o2:o2 + 6], q, o2, past[1], past[3], qd2 - q2, dqd2 - dq2, ddqd2, taul2, ddql2,
        h, started)
    q[0] = g1_1
    q[1] = g1_2
    q[2] = g2_1
    q[3] = g2_2
    q[FONTSM_K] = s[FONTSM_K] + 1.0
    return (tau1, tau2, u1, u2, s1_1, s1_2, s2_1, s2_2, k1, k2, H1, H2)


def _pid_fontsm_joint(pj: Vector, sj: Vector, q: MutableVector, o: int, past1: float, past2: float, e: float,
                      de: float, ddqd: float, taul: float, ddql: float, h: float, started: bool) -> tuple[float, ...]:
    """One joint: (sig(e)^c1, sig(e)^c2, tau, u, s1, s2, k_hat, H_hat); writes its block of q from o."""
    a1, a2, c1, c2, kp, ki, kd, kbar, mbar, eta, phi, delta, kmin, kmax, c01, c02 = pj
    y1_prev, y2_prev, s1_prev, is1_prev, iks_prev, k_hat = sj
    if e > 0.0:  # sig(e)^c
        g1 = e ** c1
        g2 = e ** c2
    elif e < 0.0:
        g1 = -((-e) ** c1)
        g2 = -((-e) ** c2)
    else:
        g1 = 0.0
        g2 = 0.0
    y1 = c01 * g1 + past1  # GL^b1 [sig(e)^c1]
    y2 = c02 * g2 + past2  # GL^(b2-1) [sig(e)^c2]
    s1 = de + a1 * y1 + a2 * y2  # (6)
    is1 = is1_prev + h * s1
    if started:  # D^(b1+1), D^b2, ds1/dt: backward differences
        d1 = (y1 - y1_prev) / h
        d2 = (y2 - y2_prev) / h
        ds1 = (s1 - s1_prev) / h
    else:
        d1 = 0.0
        d2 = 0.0
        ds1 = 0.0
    s2 = kp * s1 + ki * is1 + kd * ds1  # (8)
    if s2 > 0.0:
        iks = iks_prev + h * (k_hat + kbar)
    elif s2 < 0.0:
        iks = iks_prev - h * (k_hat + kbar)
    else:
        iks = iks_prev
    u = ddqd + a1 * d1 + a2 * d2 + (kp * s1 + ki * is1 + iks) / kd  # (13)
    H_hat = taul - mbar * ddql  # (15)
    q[o] = y1
    q[o + 1] = y2
    q[o + 2] = s1
    q[o + 3] = is1
    q[o + 4] = iks
    q[o + 5] = adaptive_update(k_hat, s2, eta, phi, delta, kmin, kmax, h)  # (12)
    return g1, g2, mbar * u + H_hat, u, s1, s2, k_hat, H_hat  # (16)


# ---------------------------------------------------------------- Van's PID-NFTSM, eqs. (17)-(22), (34)

#: parameters per joint: a1, c1, c1 - 1, a1 c1, a2, c2, 2 - c2, 1 - c2, 1 / (a2 c2), 1 / (a2 c2 K_d), K_p, K_i,
#: K_d, K_d / h, k_bar_2, h eta_bar, M_bar; then h, de_guard, printed_form (0.0 or 1.0)
NFTSM_N = 17
NFTSM_H = 2 * NFTSM_N
#: state per joint: s3 (at t_{k-1}), int s3, int (k_hat + k_bar) sign(s4), int sign(s4), k_hat; then k
NFTSM_K = 2 * 5


def pid_nftsm_parameters(a_bar_1: PerJoint, c_bar_1: PerJoint, a_bar_2: PerJoint, c_bar_2: PerJoint, K_p: PerJoint,
                         K_i: PerJoint, K_d: PerJoint, k_bar_2: PerJoint, eta_bar: PerJoint, M_bar: PerJoint, h: float,
                         de_guard: float, printed_form: bool) -> tuple[float, ...]:
    """p of :func:`pid_nftsm_evaluate` from the per-joint pairs."""
    p = []
    for i in range(2):
        a1, c1, a2, c2, kd = (float(a_bar_1[i]), float(c_bar_1[i]), float(a_bar_2[i]), float(c_bar_2[i]),
                              float(K_d[i]))
        p += [a1, c1, c1 - 1.0, a1 * c1, a2, c2, 2.0 - c2, 1.0 - c2, 1.0 / (a2 * c2), 1.0 / (a2 * c2 * kd),
              float(K_p[i]), float(K_i[i]), kd, kd / h, float(k_bar_2[i]), h * float(eta_bar[i]), float(M_bar[i])]
    return tuple(p + [float(h), float(de_guard), 1.0 if printed_form else 0.0])


def pid_nftsm_state(k_2_0: PerJoint) -> tuple[float, ...]:
    """s at t = 0: empty memory, k_hat = k_hat_2(0)."""
    return tuple([0.0] * 4 + [float(k_2_0[0])] + [0.0] * 4 + [float(k_2_0[1])] + [0.0])


def pid_nftsm_evaluate(p: Vector, s: Vector, q: MutableVector, x: Sequence[float]) -> tuple[float, ...]:
    """Outputs (tau, u, s3, s4, k_hat, H_hat, u_bar, |de|^(1-c2) per joint) of eqs. (17), (18), (21), (22),
    (34), (15); writes q."""
    qd1, qd2, dqd1, dqd2, ddqd1, ddqd2, q1, q2, dq1, dq2, taul1, taul2, ddql1, ddql2 = x
    h, guard, printed = p[NFTSM_H:NFTSM_H + 3]
    first = s[NFTSM_K] == 0.0
    tau1, u1, s3_1, s4_1, k1, H1, ub1, sg1 = _pid_nftsm_joint(
        p[0:NFTSM_N], s[0:5], q, 0, qd1 - q1, dqd1 - dq1, ddqd1, taul1, ddql1, h, guard, printed != 0.0, first)
    tau2, u2, s3_2, s4_2, k2, H2, ub2, sg2 = _pid_nftsm_joint(
        p[NFTSM_N:2 * NFTSM_N], s[5:10], q, 5, qd2 - q2, dqd2 - dq2, ddqd2, taul2, ddql2, h, guard, printed != 0.0,
        first)
    q[NFTSM_K] = s[NFTSM_K] + 1.0
    return (tau1, tau2, u1, u2, s3_1, s3_2, s4_1, s4_2, k1, k2, H1, H2, ub1, ub2, sg1, sg2)


def _pid_nftsm_joint(pj: Vector, sj: Vector, q: MutableVector, o: int, e: float, de: float, ddqd: float, taul: float,
                     ddql: float, h: float, guard: float, printed: bool, first: bool) -> tuple[float, ...]:
    """One joint: (tau, u, s3, s4, k_hat, H_hat, u_bar, |de|^(1-c2)); writes its block of q from o."""
    (a1, c1, c1m1, a1c1, a2, c2, c2p, c2s, inv_a2c2, inv_a2c2kd,
     kp, ki, kd, kd_h, kbar, h_eta, mbar) = pj
    s3_prev, int_s3_prev, int_ksig_prev, int_sgn_prev, k_hat = sj
    ae = abs(e)
    ade = abs(de)
    sig_e = ae ** c1  # sig(x)^y = |x|^y sign(x)
    if e < 0.0:
        sig_e = -sig_e
    sig_de = ade ** c2
    if de < 0.0:
        sig_de = -sig_de
    s3 = e + a1 * sig_e + a2 * sig_de  # (17)
    int_s3 = int_s3_prev + h * s3
    ds3 = 0.0 if first else (s3 - s3_prev)
    s4 = kp * s3 + ki * int_s3 + kd_h * ds3  # (18), backward difference
    sgn4 = (s4 > 0.0) - (s4 < 0.0)
    int_ksig = int_ksig_prev + h * (k_hat + kbar) * sgn4
    int_sgn = int_sgn_prev + h * sgn4
    singular = (ade if de != 0.0 else guard) ** c2s  # |de|^(1-c2), guarded only at de == 0.0
    sig_de2 = ade ** c2p  # sig(de)^(2-c2), not singular
    if de < 0.0 and not printed:
        sig_de2 = -sig_de2
    switching = (k_hat + kbar) * int_sgn if printed else int_ksig
    u_bar = inv_a2c2kd * singular * (kp * s3 + ki * int_s3 + switching)  # (34)
    u = ddqd + inv_a2c2 * sig_de2 * (1.0 + a1c1 * ae ** c1m1) + u_bar  # (22)
    H_hat = taul - mbar * ddql  # (15)
    q[o] = s3
    q[o + 1] = int_s3
    q[o + 2] = int_ksig
    q[o + 3] = int_sgn
    q[o + 4] = k_hat + h_eta * abs(s4)  # forward Euler of (21)
    return mbar * u + H_hat, u, s3, s4, k_hat, H_hat, u_bar, singular  # (22)


# ---------------------------------------------------------------- PID (Table 1)

# parameters per joint: K_p, K_i, K_d; then h. State: int e per joint.

def pid_parameters(K_p: PerJoint, K_i: PerJoint, K_d: PerJoint, h: float) -> tuple[float, ...]:
    """p of :func:`pid_evaluate` from the per-joint pairs."""
    return tuple(float(v) for v in (K_p[0], K_i[0], K_d[0], K_p[1], K_i[1], K_d[1], h))


def pid_state() -> tuple[float, float]:
    """s at t = 0."""
    return (0.0, 0.0)


def pid_evaluate(p: Vector, s: Vector, q: MutableVector, x: Sequence[float]) -> tuple[float, ...]:
    """Outputs (tau, int e per joint) of tau = K_p e + K_i int e + K_d de; writes q."""
    qd1, qd2, dqd1, dqd2, _, _, q1, q2, dq1, dq2, _, _, _, _ = x
    kp1, ki1, kd1, kp2, ki2, kd2, h = p
    e1 = qd1 - q1
    e2 = qd2 - q2
    i1 = s[0] + h * e1
    i2 = s[1] + h * e2
    q[0] = i1
    q[1] = i2
    return (kp1 * e1 + ki1 * i1 + kd1 * (dqd1 - dq1), kp2 * e2 + ki2 * i2 + kd2 * (dqd2 - dq2), i1, i2)


# ---------------------------------------------------------------- TDE-based SMC, eq. (33)

# parameters per joint: lambda_1, K, 1 / phi, M_bar. No state.

def tde_smc_parameters(lambda_1: PerJoint, K: PerJoint, phi: PerJoint, M_bar: PerJoint) -> tuple[float, ...]:
    """p of :func:`tde_smc_evaluate` from the per-joint pairs."""
    return tuple(v for i in range(2) for v in (float(lambda_1[i]), float(K[i]), 1.0 / float(phi[i]),
                                               float(M_bar[i])))


def tde_smc_evaluate(p: Vector, x: Sequence[float]) -> tuple[float, ...]:
    """Outputs (tau, u, s, H_hat per joint) of eqs. (33), (15)."""
    qd1, qd2, dqd1, dqd2, ddqd1, ddqd2, q1, q2, dq1, dq2, taul1, taul2, ddql1, ddql2 = x
    lam1, k1, inv_phi1, mbar1, lam2, k2, inv_phi2, mbar2 = p
    tau1, u1, s1, H1 = _tde_smc_joint(lam1, k1, inv_phi1, mbar1, qd1 - q1, dqd1 - dq1, ddqd1, taul1, ddql1)
    tau2, u2, s2, H2 = _tde_smc_joint(lam2, k2, inv_phi2, mbar2, qd2 - q2, dqd2 - dq2, ddqd2, taul2, ddql2)
    return (tau1, tau2, u1, u2, s1, s2, H1, H2)


def _tde_smc_joint(lam: float, k: float, inv_phi: float, mbar: float, e: float, de: float, ddqd: float, taul: float,
                   ddql: float) -> tuple[float, float, float, float]:
    """One joint: (tau, u, s, H_hat)."""
    s = de + lam * e
    z = s * inv_phi
    sat = 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)
    u = ddqd + lam * de + k * sat
    H_hat = taul - mbar * ddql  # (15)
    return mbar * u + H_hat, u, s, H_hat  # (33)
