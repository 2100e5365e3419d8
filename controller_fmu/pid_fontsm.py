"""The paper's TDE-based adaptive PID-FONTSM control law, eqs. (6)-(16) (FMI-free).

Per joint, with e = qd - q, de = dqd - dq and sig(x)^c = |x|^c sign(x)::

    s1 = de + a1 D^b1[sig(e)^c1] + a2 D^(b2-1)[sig(e)^c2]                     (6)
    s2 = Kp s1 + Ki int s1 + Kd ds1/dt                                          (8)
    u  = ddqd + a1 D^(b1+1)[sig(e)^c1] + a2 D^b2[sig(e)^c2]
         + (Kp s1 + Ki int s1 + int (k_hat + k_bar_1) sign(s2)) / Kd            (13)
    H_hat = tau(t-L) - M_bar ddq(t-L)                                           (15)
    tau   = M_bar u + H_hat                                                     (16)

and k_hat from the adaptive law (12) (:mod:`.adaptive`), k_hat(0) = k_1min.

Discretisation with sample period h, at sample k:

- y1 = GL^b1[sig(e)^c1] and y2 = GL^(b2-1)[sig(e)^c2] are Grunwald-Letnikov
  operators with zero history and a window of ``memory_length`` samples
  (:mod:`.fractional`).
- D^(b1+1) and D^b2 of (9) and (13) are the backward differences
  (y_k - y_{k-1}) / h of the same GL values, so that the discrete (9) is the
  backward difference of the discrete (6); ds1/dt in (8) is the backward
  difference of s1 (the paper does not say how s2 gets it). All three are 0 at
  k = 0.
- int s1 and int (k_hat + k_bar_1) sign(s2) use the rectangle rule
  I_k = I_{k-1} + h x_k, I_{-1} = 0; the gain stays inside the integral, as (13)
  prints it.
- k_hat_k is used at t_k and output as ``k_hat``; commit() computes k_hat_{k+1}
  from (k_hat_k, s2_k) with :func:`.adaptive.adaptive_update`.
- H_hat uses the delayed inputs prepared by the master's TDE buffer.

Units: K_p is dimensionless, K_i in 1/s and K_d in s, so s1 and s2 are in rad/s
and k_hat, k_bar_1 and the k_1 bounds in rad/s2. a_1 and a_2 carry
rad^(1-c).s^(b-1), reported as "1".
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from fmu_support.paramspec import param, require, validate_fields

from .adaptive import adaptive_update
from .base import DDQD1, DDQL1, DQ1, DQD1, Q1, QD1, TAUL1, ControlLaw
from .fractional import DEFAULT_MEMORY_LENGTH, GrunwaldLetnikov

Pair = tuple[float, float]

#: largest memory window accepted (100 s at h = 1 ms)
MAX_MEMORY_LENGTH = 100_000


@dataclasses.dataclass(frozen=True)
class PidFontsmParams:
    """Parameters of the adaptive PID-FONTSM law; defaults are Table 1 ("Our Control (16)").

    Ambiguity: Table 1's ``k1 = diag(2,2)`` is read as k_bar_1, the constant part
    of the reaching gain of eq. (11); k_hat_1(0) = k_1_min.
    """

    a_1: Pair = param((1.0, 1.0), "gain a_1 of the fractional-derivative term of the FONTSM surface, eq. (6) "
                      "(strictly rad^(1-c_1).s^(b_1-1))", "1", "pos")
    a_2: Pair = param((1.0, 1.0), "gain a_2 of the fractional-integral term of the FONTSM surface, eq. (6) "
                      "(strictly rad^(1-c_2).s^(b_2-1))", "1", "pos")
    b_1: Pair = param((0.01, 0.01), "order b_1 of the fractional derivative D^b_1 in eq. (6) (D^(b_1+1) in eq. 13)",
                      "1", "open01")
    b_2: Pair = param((0.99, 0.99), "order b_2 of the fractional integral D^(b_2-1) in eq. (6) (D^b_2 in eq. 13)",
                      "1", "open01")
    c_1: Pair = param((0.8, 0.8), "exponent c_1 of sig(e)^c_1 in eq. (6)", "1", "open01")
    c_2: Pair = param((0.8, 0.8), "exponent c_2 of sig(e)^c_2 in eq. (6)", "1", "open01")
    K_p: Pair = param((60.0, 60.0), "proportional gain K_p of the PID-FONTSM surface s2, eq. (8)", "1", "pos")
    K_i: Pair = param((0.4, 0.5), "integral gain K_i of the PID-FONTSM surface s2, eq. (8)", "1/s", "pos")
    K_d: Pair = param((4.0, 2.0), "derivative gain K_d of the PID-FONTSM surface s2, eq. (8)", "s", "pos")
    k_bar_1: Pair = param((2.0, 2.0), "constant reaching gain k_bar_1, eqs. (11) and (13) (Table 1's k1)",
                          "rad/s2", "pos")
    eta: Pair = param((1.0, 1.0), "adaptation rate eta of k_hat_1, eq. (12)", "1/s2", "pos")
    Phi: Pair = param((0.1, 0.1), "threshold Phi on |s2| switching the adaptive law, eq. (12)", "rad/s", "pos")
    Delta: Pair = param((0.04, 0.04), "small constant Delta bounding the decrease rate -1/(eta|s2| + Delta), "
                        "eq. (12)", "rad/s3", "pos")
    k_1_min: Pair = param((1.0, 1.0), "lower bound k_1min of the adaptive gain k_hat_1 and k_hat_1(0), eq. (12)",
                          "rad/s2", "pos")
    k_1_max: Pair = param((10.0, 10.0), "upper bound k_1max of the adaptive gain k_hat_1, eq. (12)", "rad/s2", "pos")
    M_bar: Pair = param((0.15, 0.15), "constant inertia M_bar of the TDE law, eqs. (4), (15) and (16)",
                        "kg.m2", "pos")
    memory_length: int = param(DEFAULT_MEMORY_LENGTH, "memory window (samples) of the Grunwald-Letnikov operators "
                               "of eqs. (6), (9) and (13)", "1", "int_pos")

    def __post_init__(self) -> None:
        validate_fields(self, "controller")
        for i in range(2):
            lo, hi = self.k_1_min[i], self.k_1_max[i]
            require(lo < hi, "controller",
                    f"k_1_min[{i + 1}] = {lo!r} must be < k_1_max[{i + 1}] = {hi!r}")
        require(self.memory_length <= MAX_MEMORY_LENGTH, "controller",
                f"memory_length = {self.memory_length!r} must be <= {MAX_MEMORY_LENGTH}")


def _floats(pair: Sequence[float]) -> list[float]:
    return [float(pair[0]), float(pair[1])]


class PidFontsmLaw(ControlLaw):
    """TDE-based adaptive PID-FONTSM control, eqs. (6)-(16); see the module docstring."""

    name = "pid_fontsm"
    Params = PidFontsmParams
    OUTPUTS = (
        ("tau", "motor torque command, eq. 16", "N.m"),
        ("u", "auxiliary control u, eq. 13", "rad/s2"),
        ("s1", "FONTSM surface, eq. 6", "rad/s"),
        ("s2", "PID-FONTSM surface, eq. 8", "rad/s"),
        ("k_hat", "adaptive reaching gain k_hat_1 at t_k, eq. 12", "rad/s2"),
        ("H_hat", "TDE estimate of the lumped dynamics, eq. 15", "N.m"),
    )

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Direct input dependencies (same joint); k_hat_k is pure state (it depends on s2 up to t_{k-1})."""
        err = ("qd", "dqd", "q", "dq")
        return {"tau": ("qd", "dqd", "ddqd", "q", "dq", "tau_delayed", "ddq_delayed"),
                "u": ("qd", "dqd", "ddqd", "q", "dq"), "s1": err, "s2": err, "k_hat": (),
                "H_hat": ("tau_delayed", "ddq_delayed")}

    def reset(self) -> None:
        p = self.params
        h = self.h
        self._a1 = _floats(p.a_1)
        self._a2 = _floats(p.a_2)
        self._c1 = _floats(p.c_1)
        self._c2 = _floats(p.c_2)
        self._Kp = _floats(p.K_p)
        self._Ki = _floats(p.K_i)
        self._Kd = _floats(p.K_d)
        self._kbar = _floats(p.k_bar_1)
        self._Mbar = _floats(p.M_bar)
        # per joint: (eta, Phi, Delta, k_min, k_max)
        self._adapt = [(float(p.eta[i]), float(p.Phi[i]), float(p.Delta[i]), float(p.k_1_min[i]),
                        float(p.k_1_max[i])) for i in range(2)]
        n = int(p.memory_length)
        self._gl1 = GrunwaldLetnikov(_floats(p.b_1), h, n)
        self._gl2 = GrunwaldLetnikov([float(b) - 1.0 for b in p.b_2], h, n)
        # committed state (values at t_{k-1}, k_hat at t_k)
        self._k = 0
        self._y1 = [0.0, 0.0]
        self._y2 = [0.0, 0.0]
        self._s1 = [0.0, 0.0]
        self._Is1 = [0.0, 0.0]
        self._Iks = [0.0, 0.0]
        self._k_hat = _floats(p.k_1_min)
        # pending values of the last evaluate (the sample at t_k)
        self._p_g1 = [0.0, 0.0]
        self._p_g2 = [0.0, 0.0]
        self._p_y1 = [0.0, 0.0]
        self._p_y2 = [0.0, 0.0]
        self._p_s1 = [0.0, 0.0]
        self._p_Is1 = [0.0, 0.0]
        self._p_Iks = [0.0, 0.0]
        self._p_s2 = [0.0, 0.0]
        self._evaluated = False

    @property
    def sample_count(self) -> int:
        """Number of committed samples (k of the next sample)."""
        return self._k

    def evaluate(self, x: Sequence[float]) -> list[float]:
        h = self.h
        started = self._k > 0
        gl1v = self._gl1.value
        gl2v = self._gl2.value
        out = [0.0] * 12
        for i in (0, 1):
            e = x[QD1 + i] - x[Q1 + i]
            de = x[DQD1 + i] - x[DQ1 + i]
            if e > 0.0:
                g1 = e ** self._c1[i]
                g2 = e ** self._c2[i]
            elif e < 0.0:
                g1 = -((-e) ** self._c1[i])
                g2 = -((-e) ** self._c2[i])
            else:
                g1 = g2 = 0.0
            y1 = gl1v(i, g1)
            y2 = gl2v(i, g2)
            a1 = self._a1[i]
            a2 = self._a2[i]
            s1 = de + a1 * y1 + a2 * y2
            Is1 = self._Is1[i] + h * s1
            if started:
                D1 = (y1 - self._y1[i]) / h
                D2 = (y2 - self._y2[i]) / h
                ds1 = (s1 - self._s1[i]) / h
            else:
                D1 = D2 = ds1 = 0.0
            Kp = self._Kp[i]
            Ki = self._Ki[i]
            Kd = self._Kd[i]
            s2 = Kp * s1 + Ki * Is1 + Kd * ds1
            k_hat = self._k_hat[i]
            if s2 > 0.0:
                Iks = self._Iks[i] + h * (k_hat + self._kbar[i])
            elif s2 < 0.0:
                Iks = self._Iks[i] - h * (k_hat + self._kbar[i])
            else:
                Iks = self._Iks[i]
            u = x[DDQD1 + i] + a1 * D1 + a2 * D2 + (Kp * s1 + Ki * Is1 + Iks) / Kd
            Mbar = self._Mbar[i]
            H_hat = x[TAUL1 + i] - Mbar * x[DDQL1 + i]
            out[i] = Mbar * u + H_hat
            out[2 + i] = u
            out[4 + i] = s1
            out[6 + i] = s2
            out[8 + i] = k_hat
            out[10 + i] = H_hat
            self._p_g1[i] = g1
            self._p_g2[i] = g2
            self._p_y1[i] = y1
            self._p_y2[i] = y2
            self._p_s1[i] = s1
            self._p_Is1[i] = Is1
            self._p_Iks[i] = Iks
            self._p_s2[i] = s2
        self._evaluated = True
        return out

    def commit(self) -> None:
        if not self._evaluated:
            raise RuntimeError("PidFontsm.commit() called before evaluate() for this sample")
        self._gl1.push(self._p_g1)
        self._gl2.push(self._p_g2)
        # swap committed and pending lists (no allocation); the pending ones are overwritten by evaluate
        self._y1, self._p_y1 = self._p_y1, self._y1
        self._y2, self._p_y2 = self._p_y2, self._y2
        self._s1, self._p_s1 = self._p_s1, self._s1
        self._Is1, self._p_Is1 = self._p_Is1, self._Is1
        self._Iks, self._p_Iks = self._p_Iks, self._Iks
        k_hat = self._k_hat
        s2 = self._p_s2
        for i in (0, 1):
            eta, Phi, Delta, k_min, k_max = self._adapt[i]
            k_hat[i] = adaptive_update(k_hat[i], s2[i], eta, Phi, Delta, k_min, k_max, self.h)
        self._k += 1
        self._evaluated = False
