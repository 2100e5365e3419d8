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
- k_hat_k is used at t_k and output as ``k_hat``; k_hat_{k+1} follows from
  (k_hat_k, s2_k) by :func:`.adaptive.adaptive_update`.
- H_hat uses the delayed inputs prepared by the master's TDE buffer.

The fast form is :func:`.kernels.pid_fontsm_evaluate` and, at commit, the
Grunwald-Letnikov push :func:`.kernels.gl_push` of the sample's sig(e)^c1, sig(e)^c2.

Units: K_p is dimensionless, K_i in 1/s and K_d in s, so s1 and s2 are in rad/s
and k_hat, k_bar_1 and the k_1 bounds in rad/s2. a_1 and a_2 carry
rad^(1-c).s^(b-1), reported as "1".
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fmu_support.paramspec import param, require, validate_fields

from . import kernels
from .base import ControlLaw, ControllerSpec
from .fractional import DEFAULT_MEMORY_LENGTH, gl_samples, gl_set_samples, gl_storage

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
        # the two Grunwald-Letnikov operators of (6) as one on four channels: b_1 on joints 1, 2, then b_2 - 1
        orders = [float(b) for b in p.b_1] + [float(b) - 1.0 for b in p.b_2]
        c0, self._ring = gl_storage(orders, h, int(p.memory_length), self.fast is not kernels)
        self._pos = 0
        self._past = self.vector([0.0] * 4)  # past parts of the four channels at the next sample
        self._p = self.vector(kernels.pid_fontsm_parameters(
            p.a_1, p.a_2, p.c_1, p.c_2, p.K_p, p.K_i, p.K_d, p.k_bar_1, p.M_bar, p.eta, p.Phi, p.Delta, p.k_1_min,
            p.k_1_max, c0[0:2], c0[2:4], h))
        # committed state (values at t_{k-1}, k_hat at t_k) and the pending one (the sample at t_k)
        self._s = self.vector(kernels.pid_fontsm_state(p.k_1_min))
        self._q = self.vector(kernels.pid_fontsm_state(p.k_1_min))
        self._evaluated = False

    def get_state(self) -> dict[str, Any]:
        state = super().get_state()
        state["_ring"] = gl_samples(self._ring)  # the samples only, the same in both forms
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state({n: v for n, v in state.items() if n != "_ring"})
        gl_set_samples(self._ring, state["_ring"])

    @property
    def sample_count(self) -> int:
        """Number of committed samples (k of the next sample)."""
        return int(self._s[kernels.FONTSM_K])

    def outputs(self, x: Sequence[float]) -> Sequence[float]:
        return self.fast.pid_fontsm_evaluate(self._p, self._s, self._q, self._past, x)

    def advance(self) -> None:
        self._s, self._q = self._q, self._s
        # push the sample's sig(e)^c (s[0:4]) into the operators; the past parts are those of t_{k+1}
        if self.fast is kernels:
            self._pos = kernels.gl_push_numpy(self._ring, self._pos, self._s, self._past)
        else:
            self._pos = self.fast.gl_push(*self._ring, self._pos, self._s, self._past)


CONTROLLERS = (
    ControllerSpec("pid_fontsm", PidFontsmLaw, "proposed TDE adaptive PID-FONTSM", "PidFontsm",
                   Path(__file__).with_name("pid_fontsm_fmu.py"), order=1),
)
