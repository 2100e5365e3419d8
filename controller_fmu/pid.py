"""PID comparison controllers of Table 1 (PID 1 and PID 2), FMI-free.

Per joint, with e = qd - q and de = dqd - dq (both from the inputs)::

    tau = K_p e + K_i int e + K_d de

int e uses the rectangle rule I_k = I_{k-1} + h e_k, I_{-1} = 0, as the other
laws. The TDE inputs and ddqd are ignored. The fast form is :func:`.kernels.pid_evaluate`.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

from fmu_support.paramspec import param, validate_fields

from . import kernels
from .base import ControlLaw, ControllerSpec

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

    def __init__(self, params: PidParams | None = None, sample_period: float = 1e-3,
                 fast: ModuleType | None = None) -> None:
        super().__init__(params, sample_period, fast)

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Direct input dependencies (same joint): no TDE inputs, no ddqd."""
        return {"tau": ("qd", "dqd", "q", "dq"), "int_e": ("qd", "q")}

    def reset(self) -> None:
        p = self.params
        self._p = self.vector(kernels.pid_parameters(p.K_p, p.K_i, p.K_d, self.h))
        self._s = self.vector(kernels.pid_state())  # int e up to t_{k-1}
        self._q = self.vector(kernels.pid_state())  # pending: int e up to t_k
        self._evaluated = False

    def outputs(self, x: Sequence[float]) -> Sequence[float]:
        return self.fast.pid_evaluate(self._p, self._s, self._q, x)

    def advance(self) -> None:
        self._s, self._q = self._q, self._s


CONTROLLERS = (
    ControllerSpec("pid1", PidLaw, "PID 1", "Pid", Path(__file__).with_name("pid_fmu.py"), PRESETS["pid1"], order=3),
    ControllerSpec("pid2", PidLaw, "PID 2", "Pid", Path(__file__).with_name("pid_fmu.py"), PRESETS["pid2"], order=4),
)
