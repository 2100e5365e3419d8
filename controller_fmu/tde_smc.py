"""Traditional TDE-based sliding-mode control, eq. (33) (FMI-free).

Per joint, with e = qd - q, de = dqd - dq and sat(z) = min(1, max(-1, z))::

    s     = de + lambda_1 e
    u     = ddqd + lambda_1 de + K sat(s / phi)
    H_hat = tau(t-L) - M_bar ddq(t-L)                       (15)
    tau   = M_bar u + H_hat                                 (33)

As the paper states, sat(s / phi) with the boundary layer phi replaces the
sign(s) of (33). With ddq = u, ds = -K sat(s / phi). Defaults are Table 1,
row 5; M_bar is "the same as ours". The law has no memory: commit() only
checks the call order. The fast form is :func:`.kernels.tde_smc_evaluate`.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

from fmu_support.paramspec import param, validate_fields

from . import kernels
from .base import INPUTS, ControlLaw, ControllerSpec
from .pid_fontsm import PidFontsmParams

Pair = tuple[float, float]


@dataclasses.dataclass(frozen=True)
class TdeSmcParams:
    """Parameters of the TDE-based SM control (Table 1, row 5)."""

    lambda_1: Pair = param((2.0, 2.0), "sliding-surface slope lambda_1 of s = de + lambda_1 e, eq. (33)", "1/s", "pos")
    K: Pair = param((1.0, 1.0), "switching gain K of K sat(s/phi), eq. (33)", "rad/s2", "pos")
    phi: Pair = param((0.1, 0.05), "boundary-layer width phi of sat(s/phi) replacing sign(s) in eq. (33)",
                      "rad/s", "pos")
    M_bar: Pair = param(PidFontsmParams().M_bar, "TDE constant inertia M_bar, eqs. (15), (33) (Table 1: as ours)",
                        "kg.m2", "pos")

    def __post_init__(self) -> None:
        validate_fields(self, "controller")


class TdeSmcLaw(ControlLaw):
    """tau = M_bar (ddqd + lambda_1 de + K sat(s/phi)) + tau(t-L) - M_bar ddq(t-L), eq. (33)."""

    name = "tde_smc"
    OUTPUTS = (
        ("tau", "motor torque tau = M_bar u + H_hat, eq. (33)", "N.m"),
        ("u", "desired-acceleration control u = ddqd + lambda_1 de + K sat(s/phi), eq. (33)", "rad/s2"),
        ("s", "sliding surface s = de + lambda_1 e, eq. (33)", "rad/s"),
        ("H_hat", "TDE estimate H_hat = tau(t-L) - M_bar ddq(t-L), eq. (15)", "N.m"),
    )
    Params = TdeSmcParams

    def __init__(self, params: TdeSmcParams | None = None, sample_period: float = 1e-3,
                 fast: ModuleType | None = None) -> None:
        super().__init__(params, sample_period, fast)

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Direct input dependencies (same joint)."""
        return {"tau": tuple(b for b, _, _ in INPUTS), "u": ("qd", "dqd", "ddqd", "q", "dq"),
                "s": ("qd", "dqd", "q", "dq"), "H_hat": ("tau_delayed", "ddq_delayed")}

    def reset(self) -> None:
        p = self.params
        self._p = self.vector(kernels.tde_smc_parameters(p.lambda_1, p.K, p.phi, p.M_bar))
        self._evaluated = False

    def outputs(self, x: Sequence[float]) -> Sequence[float]:
        return self.fast.tde_smc_evaluate(self._p, x)


CONTROLLERS = (
    ControllerSpec("tde_smc", TdeSmcLaw, "TDE-based SMC", "TdeSmc", Path(__file__).with_name("tde_smc_fmu.py"),
                   order=5),
)
