"""The paper's control laws and the Grunwald-Letnikov closed forms, written out again from the
equations, independently of controller_fmu (plain floats and scipy), for the tests to check against."""
from __future__ import annotations

import math

import numpy as np
from scipy.special import binom, gamma, gammaln

# Table 1, "Our Control (16)":
# a1 = a2 = diag(1,1), b1 = 0.01 diag(1,1), b2 = diag(0.99,0.99), c1 = c2 = diag(0.8,0.8),
# Kp = diag(60,60), Ki = diag(0.4,0.5), Kd = diag(4,2), k1 = diag(2,2) (= k_bar_1), eta = diag(1,1),
# Phi = 0.1 diag(1,1), Delta = 0.01 diag(4,4), k1min = diag(1,1), k1max = diag(10,10), Mbar = diag(0.15,0.15),
# k_hat_1(t=0) = k1min.
PID_FONTSM_TABLE_1 = dict(
    a_1=(1.0, 1.0), a_2=(1.0, 1.0), b_1=(0.01, 0.01), b_2=(0.99, 0.99), c_1=(0.8, 0.8), c_2=(0.8, 0.8),
    K_p=(60.0, 60.0), K_i=(0.4, 0.5), K_d=(4.0, 2.0), k_bar_1=(2.0, 2.0), eta=(1.0, 1.0), Phi=(0.1, 0.1),
    Delta=(0.04, 0.04), k_1_min=(1.0, 1.0), k_1_max=(10.0, 10.0), M_bar=(0.15, 0.15),
)


def sgn(x):
    return (x > 0) - (x < 0)


def sig(x, c):
    """sig(x)^c = |x|^c sign(x), sign(0) = 0."""
    return math.copysign(abs(x) ** c, x) if x != 0 else 0.0


# ---------------------------------------------------------------- Grunwald-Letnikov

def gl_weights_binom(alpha, n):
    """The first n GL weights as signed binomials (-1)^j binom(alpha, j), from scipy."""
    j = np.arange(n)
    return (-1.0) ** j * binom(alpha, j)


def gl_w(alpha, j):
    """Grunwald-Letnikov weight (-1)^j binom(alpha, j), from scipy (independent of the code under test)."""
    return (-1.0) ** j * float(binom(alpha, j))


def gl_direct_sum(w, f, h, alpha, n_mem):
    """y_k = h^-a sum_{j=0}^{min(k, N-1)} w_j f_{k-j} for every k, summed naively."""
    return np.array([h ** -alpha * sum(w[j] * f[k - j] for j in range(min(k, n_mem - 1) + 1))
                     for k in range(len(f))])


def rl_power(alpha, p, t):
    """Riemann-Liouville D^a t^p = Gamma(p+1)/Gamma(p+1-a) t^(p-a) (terminal 0)."""
    return gamma(p + 1) / gamma(p + 1 - alpha) * t ** (p - alpha)


def gl_power_lead(alpha, p, h):
    """First-order error term of GL on t^p at t = 1: -(a h/2) Gamma(p+1)/Gamma(p-a)."""
    return -(alpha * h / 2.0) * gamma(p + 1) / gamma(p - alpha)


def rl_constant(alpha, t):
    """Riemann-Liouville D^a 1 = t^-a / Gamma(1-a) (terminal 0)."""
    return t ** (-alpha) / gamma(1 - alpha)


def gl_constant(alpha, h, k):
    """The GL value on a constant 1 at samples k: h^-a Gamma(k+1-a) / (Gamma(1-a) k!)."""
    return h ** (-alpha) * np.exp(gammaln(k + 1 - alpha) - gammaln(1 - alpha) - gammaln(k + 1))


def tail_bound_scipy(alpha, h, n_mem, k, f_max):
    """Window truncation bound h^-a f_max |P_k - P_{N-1}|, P_n = Gamma(n+1-a)/(Gamma(1-a) Gamma(n+1))."""
    def P(n):
        return np.exp(gammaln(n + 1 - alpha) - gammaln(1 - alpha) - gammaln(n + 1))
    return h ** (-alpha) * f_max * abs(P(k) - P(n_mem - 1))


# ---------------------------------------------------------------- PID-FONTSM, eqs. (6)-(16)

def pid_fontsm_first_samples(p, i, x0, x1, h):
    """Joint i of the PID-FONTSM law for the samples x0, x1 (flat inputs), written out term by term.

    Returns (tau, u, s1, s2, k_hat, H_hat) at k = 0 and at k = 1, and k_hat at k = 2.
    """
    a1, a2, b1, b2, c1, c2 = p.a_1[i], p.a_2[i], p.b_1[i], p.b_2[i], p.c_1[i], p.c_2[i]
    Kp, Ki, Kd, kbar, Mbar = p.K_p[i], p.K_i[i], p.K_d[i], p.k_bar_1[i], p.M_bar[i]
    eta, Phi, Delta, kmin, kmax = p.eta[i], p.Phi[i], p.Delta[i], p.k_1_min[i], p.k_1_max[i]
    al1, al2 = b1, b2 - 1.0  # orders of the two operators of (6)

    # ---- sample k = 0 (zero history, no backward differences yet)
    e0, de0 = x0[i] - x0[6 + i], x0[2 + i] - x0[8 + i]
    g1_0, g2_0 = sig(e0, c1), sig(e0, c2)
    y1_0 = h ** -al1 * g1_0
    y2_0 = h ** -al2 * g2_0
    s1_0 = de0 + a1 * y1_0 + a2 * y2_0
    Is1_0 = h * s1_0
    s2_0 = Kp * s1_0 + Ki * Is1_0 + Kd * 0.0
    khat_0 = kmin
    Iks_0 = h * (khat_0 + kbar) * sgn(s2_0)
    u_0 = x0[4 + i] + 0.0 + 0.0 + (Kp * s1_0 + Ki * Is1_0 + Iks_0) / Kd
    H_0 = x0[10 + i] - Mbar * x0[12 + i]
    tau_0 = Mbar * u_0 + H_0
    # k_hat at k_min: rate eta |s2|
    khat_1 = min(max(khat_0 + h * eta * abs(s2_0), kmin), kmax)

    # ---- sample k = 1
    e1, de1 = x1[i] - x1[6 + i], x1[2 + i] - x1[8 + i]
    g1_1, g2_1 = sig(e1, c1), sig(e1, c2)
    y1_1 = h ** -al1 * (gl_w(al1, 0) * g1_1 + gl_w(al1, 1) * g1_0)
    y2_1 = h ** -al2 * (gl_w(al2, 0) * g2_1 + gl_w(al2, 1) * g2_0)
    D1 = (y1_1 - y1_0) / h
    D2 = (y2_1 - y2_0) / h
    s1_1 = de1 + a1 * y1_1 + a2 * y2_1
    Is1_1 = Is1_0 + h * s1_1
    ds1_1 = (s1_1 - s1_0) / h
    s2_1 = Kp * s1_1 + Ki * Is1_1 + Kd * ds1_1
    Iks_1 = Iks_0 + h * (khat_1 + kbar) * sgn(s2_1)
    u_1 = x1[4 + i] + a1 * D1 + a2 * D2 + (Kp * s1_1 + Ki * Is1_1 + Iks_1) / Kd
    H_1 = x1[10 + i] - Mbar * x1[12 + i]
    tau_1 = Mbar * u_1 + H_1
    # k = 2: between the bounds, the rate is beta(s2)
    beta = eta * abs(s2_1) if abs(s2_1) >= Phi else -1.0 / (eta * abs(s2_1) + Delta)
    khat_2 = min(max(khat_1 + h * beta, kmin), kmax)
    return (tau_0, u_0, s1_0, s2_0, khat_0, H_0), (tau_1, u_1, s1_1, s2_1, khat_1, H_1), khat_2


def pid_fontsm_reference_run(p, xs, h):
    """Naive re-implementation of the discrete PID-FONTSM law (full sums over the window)."""
    n_mem = p.memory_length
    hist = {key: ([], []) for key in ("g1", "g2")}
    prev = [dict(y1=0.0, y2=0.0, s1=0.0, Is1=0.0, Iks=0.0, khat=p.k_1_min[i]) for i in range(2)]
    outs = []
    for k, x in enumerate(xs):
        out = [0.0] * 12
        for i in range(2):
            st = prev[i]
            e, de = x[i] - x[6 + i], x[2 + i] - x[8 + i]
            g1, g2 = sig(e, p.c_1[i]), sig(e, p.c_2[i])
            hist["g1"][i].append(g1)
            hist["g2"][i].append(g2)
            ys = []
            for key, al in (("g1", p.b_1[i]), ("g2", p.b_2[i] - 1.0)):
                f = hist[key][i]
                ys.append(h ** -al * sum(gl_w(al, j) * f[k - j] for j in range(min(k, n_mem - 1) + 1)))
            y1, y2 = ys
            D1 = (y1 - st["y1"]) / h if k else 0.0
            D2 = (y2 - st["y2"]) / h if k else 0.0
            s1 = de + p.a_1[i] * y1 + p.a_2[i] * y2
            Is1 = st["Is1"] + h * s1
            ds1 = (s1 - st["s1"]) / h if k else 0.0
            s2 = p.K_p[i] * s1 + p.K_i[i] * Is1 + p.K_d[i] * ds1
            Iks = st["Iks"] + h * (st["khat"] + p.k_bar_1[i]) * sgn(s2)
            u = x[4 + i] + p.a_1[i] * D1 + p.a_2[i] * D2 + (p.K_p[i] * s1 + p.K_i[i] * Is1 + Iks) / p.K_d[i]
            Hh = x[10 + i] - p.M_bar[i] * x[12 + i]
            out[i::2] = [p.M_bar[i] * u + Hh, u, s1, s2, st["khat"], Hh]
            kh = st["khat"]
            if kh == p.k_1_max[i]:
                r = -p.eta[i] * abs(s2)
            elif kh == p.k_1_min[i]:
                r = p.eta[i] * abs(s2)
            elif abs(s2) >= p.Phi[i]:
                r = p.eta[i] * abs(s2)
            else:
                r = -1.0 / (p.eta[i] * abs(s2) + p.Delta[i])
            prev[i] = dict(y1=y1, y2=y2, s1=s1, Is1=Is1, Iks=Iks,
                           khat=min(max(kh + h * r, p.k_1_min[i]), p.k_1_max[i]))
        outs.append(out)
    return outs


# ---------------------------------------------------------------- Van's PID-NFTSM, eqs. (17)-(22)

# Table 1, "Van's Control (22)", per joint: a_bar_1 = a_bar_2 = 1, c_bar_1 = c_bar_2 = 1.25, eta_bar = 0.6;
# "others remain the same as ours": K_p, K_i, K_d, k1 = 2, M_bar = 0.15, k_hat(t=0) = k1min = 1.
A1, A2, C1, C2 = 1.0, 1.0, 1.25, 1.25
KP, KI, KD = (60.0, 60.0), (0.4, 0.5), (4.0, 2.0)
KBAR, ETA, K0, MB = 2.0, 0.6, 1.0, 0.15


def van_ds3(e, de, dde):
    """ds3 of (19), the analytic derivative of (17): de (1 + a1 c1 |e|^(c1-1)) + a2 c2 |de|^(c2-1) dde."""
    return de * (1 + A1 * C1 * abs(e) ** (C1 - 1)) + A2 * C2 * abs(de) ** (C2 - 1) * dde


def van_first_two_samples(j, x0, x1, h, printed=False):
    """Van's law (Table 1) on joint j for the samples x0, x1 (flat inputs, joint index fastest).

    Returns one dict per sample with s3, s4, k_hat, singular_term, u_bar, u, H_hat and tau. ``printed``:
    (22) as printed, |de|^(2-c2) without sign(de) and (k_hat + k_bar) times int sign(s4).
    """
    outs = []
    s3_prev = I3 = Ks = Isgn = 0.0
    khat = K0
    s4_prev = 0.0
    for k, x in enumerate((x0, x1)):
        qd, dqd, ddqd, q, dq, taul, ddql = x[j::2]
        e = qd - q
        de = dqd - dq
        s3 = e + A1 * sig(e, C1) + A2 * sig(de, C2)
        I3 += h * s3
        s4 = KP[j] * s3 + KI[j] * I3 + (KD[j] * (s3 - s3_prev) / h if k else KD[j] * 0.0)
        if k:
            khat = K0 + h * ETA * abs(s4_prev)
        Ks += h * (khat + KBAR) * sgn(s4)
        Isgn += h * sgn(s4)
        singular = abs(de) ** (1 - C2)
        switching = (khat + KBAR) * Isgn if printed else Ks
        ubar = singular / (A2 * C2 * KD[j]) * (KP[j] * s3 + KI[j] * I3 + switching)
        odd = 1 if printed else sgn(de)
        u = ddqd + abs(de) ** (2 - C2) * odd / (A2 * C2) * (1 + A1 * C1 * abs(e) ** (C1 - 1)) + ubar
        hhat = taul - MB * ddql
        outs.append(dict(s3=s3, s4=s4, k_hat=khat, singular_term=singular, u_bar=ubar, u=u, H_hat=hhat,
                         tau=MB * u + hhat))
        s3_prev, s4_prev = s3, s4
    return outs


# ---------------------------------------------------------------- TDE-based SM control, eq. (33)

def tde_smc_sample(x, j, lam, K, phi, M):
    """(s, u, H_hat, tau) of eq. (33) with sat(s/phi) for joint j and the flat inputs x."""
    e = x[j] - x[6 + j]
    de = x[2 + j] - x[8 + j]
    s = de + lam * e
    sat = max(-1.0, min(1.0, s / phi))
    u = x[4 + j] + lam * de + K * sat
    hhat = x[10 + j] - M * x[12 + j]
    return s, u, hhat, M * u + hhat
