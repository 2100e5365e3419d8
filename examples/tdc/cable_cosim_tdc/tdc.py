"""Classic time-delay control, TDC (Youcef-Toumi and Ito, 1990), FMI-free: the simplest TDE law.

Per joint, with e = qd - q and de = dqd - dq (all from the inputs)::

    u     = ddqd + K_d de + K_p e
    H_hat = tau(t-L) - M_bar ddq(t-L)              (the TDE estimate, eq. (15) of the paper)
    tau   = M_bar u + H_hat

With a perfect estimate the error obeys de' + K_d de + K_p e = 0: the defaults K_p = 100 1/s2 and
K_d = 20 1/s place both poles at -10 rad/s (critically damped). M_bar is the paper's (Table 1), and
the delayed signals are those the master's TDE buffer provides. The law has no memory.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from controller_fmu.base import ControlLaw, ControllerSpec
from controller_fmu.pid_fontsm import PidFontsmParams
from fmu_support.paramspec import param, validate_fields

Pair = tuple[float, float]


@dataclasses.dataclass(frozen=True)
class TdcParams:
    """Gains of the error dynamics and the TDE constant inertia."""

    K_p: Pair = param((100.0, 100.0), "position gain K_p of u = ddqd + K_d de + K_p e", "1/s2", "pos")
    K_d: Pair = param((20.0, 20.0), "velocity gain K_d of u = ddqd + K_d de + K_p e", "1/s", "pos")
    M_bar: Pair = param(PidFontsmParams().M_bar, "TDE constant inertia M_bar of tau = M_bar u + H_hat "
                        "(Table 1: as the proposed law's)", "kg.m2", "pos")

    def __post_init__(self) -> None:
        validate_fields(self, "controller")


class TdcLaw(ControlLaw):
    """tau = M_bar (ddqd + K_d de + K_p e) + tau(t-L) - M_bar ddq(t-L) per joint; see the module docstring."""

    name = "tdc"
    OUTPUTS = (
        ("tau", "motor torque tau = M_bar u + H_hat", "N.m"),
        ("u", "desired acceleration u = ddqd + K_d de + K_p e", "rad/s2"),
        ("H_hat", "TDE estimate H_hat = tau(t-L) - M_bar ddq(t-L)", "N.m"),
    )
    Params = TdcParams

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Direct input dependencies (same joint)."""
        return {"tau": ("qd", "dqd", "ddqd", "q", "dq", "tau_delayed", "ddq_delayed"),
                "u": ("qd", "dqd", "ddqd", "q", "dq"), "H_hat": ("tau_delayed", "ddq_delayed")}

    def reset(self) -> None:
        self._evaluated = False

    def outputs(self, x: Sequence[float]) -> Sequence[float]:
        # x: qd[1..2], dqd, ddqd, q, dq, tau_delayed, ddq_delayed (controller_fmu.base.INPUT_NAMES)
        p = self.params
        tau, u, h_hat = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        for i in (0, 1):
            e, de = x[i] - x[6 + i], x[2 + i] - x[8 + i]
            u[i] = x[4 + i] + p.K_d[i] * de + p.K_p[i] * e
            h_hat[i] = x[10 + i] - p.M_bar[i] * x[12 + i]
            tau[i] = p.M_bar[i] * u[i] + h_hat[i]
        return [*tau, *u, *h_hat]


CONTROLLERS = (
    ControllerSpec("tdc", TdcLaw, "classic TDC (Youcef-Toumi)", "Tdc", Path(__file__).with_name("tdc_fmu.py")),
)
