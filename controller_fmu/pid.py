"""PID comparison controllers of Table 1 (PID 1 and PID 2), FMI-free.

Per joint, with e = qd - q and de = dqd - dq (both from the inputs)::

    tau = K_p e + K_i int e + K_d de

int e uses the rectangle rule I_k = I_{k-1} + h e_k, I_{-1} = 0, as the other
laws. The TDE inputs and ddqd are ignored.
"""
from __future__ import annotations

import dataclasses

from fmu_support.paramspec import param, validate_fields

from .base import DQ1, DQ2, DQD1, DQD2, Q1, Q2, QD1, QD2, ControlLaw

Pair = tuple[float, float]


@dataclasses.dataclass(frozen=True)
class PidParams:
    """PID gains; defaults are PID 1 of Table 1 (see PRESETS for PID 2).

    Gains may be zero (a P, PD or PI law is a valid special case), not negative.
    """

    K_p: Pair = param((1500.0, 1500.0), "proportional gain of tau = K_p e + K_i int e + K_d de (Table 1, PID)",
                      "N.m/rad", "nonneg")
    K_i: Pair = param((1500.0, 1500.0), "integral gain of tau = K_p e + K_i int e + K_d de (Table 1, PID)",
                      "N.m/(rad.s)", "nonneg")
    K_d: Pair = param((50.0, 50.0), "derivative gain of tau = K_p e + K_i int e + K_d de (Table 1, PID)",
                      "N.m.s/rad", "nonneg")

    def __post_init__(self) -> None:
        validate_fields(self, "controller")


#: Table 1: PID 1 (K_p = K_i = 1.5e3, K_d = 50) and PID 2 (K_p = K_i = 2e3, K_d = 20), both joints.
PRESETS: dict[str, PidParams] = {
    "pid1": PidParams(K_p=(1500.0, 1500.0), K_i=(1500.0, 1500.0), K_d=(50.0, 50.0)),
    "pid2": PidParams(K_p=(2000.0, 2000.0), K_i=(2000.0, 2000.0), K_d=(20.0, 20.0)),
}


class PidLaw(ControlLaw):
    """tau = K_p e + K_i int e + K_d de per joint; see the module docstring."""

    name = "pid"
    OUTPUTS = (
        ("tau", "motor torque tau = K_p e + K_i int e + K_d de (Table 1, PID)", "N.m"),
        ("int_e", "integral of the position error e = qd - q (rectangle rule)", "rad.s"),
    )
    Params = PidParams

    def __init__(self, params: PidParams | None = None, sample_period: float = 1e-3) -> None:
        super().__init__(params, sample_period)

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Direct input dependencies (same joint): no TDE inputs, no ddqd."""
        return {"tau": ("qd", "dqd", "q", "dq"), "int_e": ("qd", "q")}

    def reset(self) -> None:
        p = self.params
        self._g = tuple((float(p.K_p[i]), float(p.K_i[i]), float(p.K_d[i])) for i in range(2))
        self._int_e = [0.0, 0.0]
        self._pending: list[float] | None = None

    def evaluate(self, x) -> list[float]:
        h = self.h
        (kp1, ki1, kd1), (kp2, ki2, kd2) = self._g
        e1 = x[QD1] - x[Q1]
        e2 = x[QD2] - x[Q2]
        i1 = self._int_e[0] + h * e1
        i2 = self._int_e[1] + h * e2
        self._pending = [i1, i2]
        return [kp1 * e1 + ki1 * i1 + kd1 * (x[DQD1] - x[DQ1]),
                kp2 * e2 + ki2 * i2 + kd2 * (x[DQD2] - x[DQ2]),
                i1, i2]

    def commit(self) -> None:
        if self._pending is None:
            raise RuntimeError("commit() called before evaluate()")
        self._int_e = self._pending
        self._pending = None
