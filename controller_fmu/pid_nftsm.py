"""Van's TDE-based adaptive PID-NFTSM control, section 3.2, eqs. (17)-(22) (FMI-free).

The paper's comparison controller ("Van's control (22)"), with TDE for H as the
paper uses it. Per joint, with e = qd - q, de = dqd - dq and
sig(x)^y = |x|^y sign(x)::

    s3    = e + a1 sig(e)^c1 + a2 sig(de)^c2                                          (17)
    s4    = Kp s3 + Ki int s3 + Kd ds3/dt                                             (18)
    u     = ddqd + (a2 c2)^-1 sig(de)^(2-c2) (1 + a1 c1 |e|^(c1-1)) + u_bar           (22)
    u_bar = (a2 c2 Kd)^-1 |de|^(1-c2) (Kp s3 + Ki int s3 + int (k_hat + k_bar) sign(s4))   (34)
    tau   = M_bar u + H_hat,  H_hat = tau(t-L) - M_bar ddq(t-L)                       (22), (15)
    d/dt k_hat = eta_bar |s4|                                                         (21)

u solves (18)-(20), ds4 = -(k_hat + k_bar) sign(s4), for ddq = u. Where (22) as
printed differs from that derivation, the derivation is implemented
(``printed_form = 1`` selects the printed forms of 2 and 3):

1. (22) and (19) print ``dqd`` where ``ddqd`` is meant (u is an acceleration).
2. (22) prints ``|de|^(2-c2)`` without the sign of de; the derivation gives the
   odd sig(de)^(2-c2).
3. (22) prints ``(k_hat + k_bar) int sign(s4)``; integrating (20) with a
   time-varying k_hat gives ``int (k_hat + k_bar) sign(s4)``, the structure of (13).

Parameters: Table 1, row 2; "others remain the same as the ones of our
control" (K_p, K_i, K_d, k_bar_2, M_bar, k_hat_2(0)). The text under (17)
demands c_bar_1 > c_bar_2 but Table 1 sets both to 1.25: Table 1 is kept and
the check is c_bar_1 >= c_bar_2. a_bar and c_bar are numbers, so s3 and s4 are
in rad and k_hat, k_bar_2 in rad/s.

The singular element |de|^(1-c2) (1 - c2 < 0, Remark 3.4) is computed exactly
for every de != 0. Only de == 0.0 exactly, a division by zero, is guarded: |de|
is replaced by ``de_guard`` (default 2**-52, the smallest non-zero |dqd - dq|
for velocities of order 1 rad/s). The output ``singular_term`` records it.

Discretisation with sample period h: integrals by the rectangle rule
I_k = I_{k-1} + h x_k, I_{-1} = 0; ds3/dt the backward difference, 0 at k = 0;
k_hat_k is used at t_k and commit() takes the forward-Euler step of (21),
k_hat_{k+1} = k_hat_k + h eta_bar |s4_k|. The fast form is :func:`.kernels.pid_nftsm_evaluate`.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

from fmu_support.paramspec import param, require, validate_fields

from . import kernels
from .base import INPUTS, ControlLaw, ControllerSpec
from .pid_fontsm import PidFontsmParams

#: Table 1, row 2: "others remain the same as the ones of our control"
_OURS = PidFontsmParams()

Pair = tuple[float, float]

#: default guard: |de| used in |de|^(1-c_bar_2) when de == 0.0 exactly (machine epsilon, 2**-52)
DE_GUARD_DEFAULT = 2.0 ** -52


@dataclasses.dataclass(frozen=True)
class PidNftsmParams:
    """Parameters of Van's adaptive PID-NFTSM control; defaults are Table 1, row 2.

    Per joint c_bar_1 >= c_bar_2 ((17) demands >, Table 1 sets them equal).
    """

    a_bar_1: Pair = param((1.0, 1.0), "NFTSM gain a_bar_1 of sig(e)^c_bar_1, eq. (17)", "1", "pos")
    a_bar_2: Pair = param((1.0, 1.0), "NFTSM gain a_bar_2 of sig(de)^c_bar_2, eq. (17)", "1", "pos")
    c_bar_1: Pair = param((1.25, 1.25), "NFTSM exponent c_bar_1 of sig(e), eq. (17); >= c_bar_2", "1", "gt1")
    c_bar_2: Pair = param((1.25, 1.25), "NFTSM exponent c_bar_2 of sig(de), eq. (17); in (1, 2)", "1", "open12")
    K_p: Pair = param(_OURS.K_p, "PID-NFTSM proportional gain K_bar_p, eq. (18)", "1", "pos")
    K_i: Pair = param(_OURS.K_i, "PID-NFTSM integral gain K_bar_i, eq. (18)", "1/s", "pos")
    K_d: Pair = param(_OURS.K_d, "PID-NFTSM derivative gain K_bar_d, eq. (18)", "s", "pos")
    k_bar_2: Pair = param(_OURS.k_bar_1, "constant reaching gain k_bar_2, eq. (20) (Table 1: k1 of our control)",
                          "rad/s", "pos")
    eta_bar: Pair = param((0.6, 0.6), "adaptation rate eta_bar of d/dt k_hat_2 = eta_bar |s4|, eq. (21)", "1/s2", "pos")
    k_2_0: Pair = param(_OURS.k_1_min,
                        "initial adaptive reaching gain k_hat_2(0), eq. (21) (Table 1: as k_hat_1(0) = k1min)",
                        "rad/s", "pos")
    M_bar: Pair = param(_OURS.M_bar, "TDE constant inertia M_bar, eqs. (15), (22)", "kg.m2", "pos")
    de_guard: float = param(DE_GUARD_DEFAULT,
                            "|de| substituted in the singular element |de|^(1-c_bar_2) of eq. (22) only when de == 0.0 "
                            "exactly (literal division by zero)", "rad/s", "pos")
    printed_form: int = param(0, "1: eqs. (22) and (34) exactly as printed, i.e. |de|^(2-c_bar_2) without the sign "
                                 "of de and (k_hat_2 + k_bar_2) times the integral of sign(s4); 0: the law derived "
                                 "from (18)-(20) (see the module docstring)", "1", "int01")

    def __post_init__(self) -> None:
        validate_fields(self, "controller")
        for i in range(2):
            c1, c2 = self.c_bar_1[i], self.c_bar_2[i]
            require(c1 >= c2, "controller",
                    f"c_bar_1[{i + 1}] = {c1!r} must be >= c_bar_2[{i + 1}] = {c2!r} "
                    "(eq. (17) demands c_bar_1 > c_bar_2; Table 1 sets them equal)")


class PidNftsmLaw(ControlLaw):
    """Van's TDE-based adaptive PID-NFTSM control, eqs. (17)-(22); see the module docstring."""

    name = "pid_nftsm"
    OUTPUTS = (
        ("tau", "motor torque tau = M_bar u + H_hat, eq. (22)", "N.m"),
        ("u", "desired-acceleration control u, eq. (22) as derived from (18)-(20)", "rad/s2"),
        ("s3", "NFTSM surface s3, eq. (17)", "rad"),
        ("s4", "PID-NFTSM surface s4, eq. (18)", "rad"),
        ("k_hat", "adaptive reaching gain k_hat_2 used at this sample, eq. (21)", "rad/s"),
        ("H_hat", "TDE estimate H_hat = tau(t-L) - M_bar ddq(t-L), eq. (15)", "N.m"),
        ("u_bar", "singular part u_bar of u, eq. (34)", "rad/s2"),
        ("singular_term", "singular element |de|^(1-c_bar_2) of eqs. (22), (34), a number: its dimension "
                          "(rad/s)^(1-c_bar_2) has no integer-exponent SI unit", "1"),
    )
    Params = PidNftsmParams

    def __init__(self, params: PidNftsmParams | None = None, sample_period: float = 1e-3,
                 fast: ModuleType | None = None) -> None:
        super().__init__(params, sample_period, fast)

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Direct input dependencies (same joint); k_hat is pure state."""
        err = ("qd", "dqd", "q", "dq")
        return {"tau": tuple(b for b, _, _ in INPUTS), "u": ("qd", "dqd", "ddqd", "q", "dq"), "s3": err,
                "s4": err, "k_hat": (), "H_hat": ("tau_delayed", "ddq_delayed"), "u_bar": err,
                "singular_term": ("dqd", "dq")}

    def reset(self) -> None:
        p = self.params
        self._p = self.vector(kernels.pid_nftsm_parameters(
            p.a_bar_1, p.c_bar_1, p.a_bar_2, p.c_bar_2, p.K_p, p.K_i, p.K_d, p.k_bar_2, p.eta_bar, p.M_bar,
            self.h, p.de_guard, p.printed_form))
        # committed state (s3 at t_{k-1}, the integrals up to t_{k-1}, k_hat at t_k) and the pending one
        self._s = self.vector(kernels.pid_nftsm_state(p.k_2_0))
        self._q = self.vector(kernels.pid_nftsm_state(p.k_2_0))
        self._evaluated = False

    @property
    def sample_count(self) -> int:
        """Number of committed samples (k of the next sample)."""
        return int(self._s[kernels.NFTSM_K])

    def outputs(self, x: Sequence[float]) -> Sequence[float]:
        return self.fast.pid_nftsm_evaluate(self._p, self._s, self._q, x)

    def advance(self) -> None:
        self._s, self._q = self._q, self._s


CONTROLLERS = (
    ControllerSpec("pid_nftsm", PidNftsmLaw, "Van's TDE adaptive PID-NFTSM", "PidNftsm",
                   Path(__file__).with_name("pid_nftsm_fmu.py"), order=2),
)
