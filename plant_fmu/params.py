"""Plant constants of section 4.1 and the initial state of Table 1."""
from __future__ import annotations

import dataclasses
import math

from fmu_support.paramspec import param, require, validate_fields

DEG = math.pi / 180.0
Pair = tuple[float, float]


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """Cable-driven 2-DOF manipulator (paper section 4.1, Table 1 initial state).

    Defaults are the paper's values. Friction follows eq. (32); at zero velocity the
    integrator applies Coulomb's law as stick-slip (docs/plant.md).
    The disturbance is tau_d = tau_d_amplitude * sin(tau_d_frequency * t) on
    both joints (paper: sin(pi t / 2) N.m). Every constant and initial value is bounded
    (:data:`fmu_support.paramspec.PHYS_MAX`), masses, lengths, inertias and stiffnesses also
    from below, so that the model's arithmetic stays finite.
    """

    m1: float = param(1.0, "mass of link 1", "kg", "phys")
    m2: float = param(1.0, "mass of link 2", "kg", "phys")
    l1: float = param(1.0, "length of link 1", "m", "phys")
    l2: float = param(0.8, "length of link 2", "m", "phys")
    F_v: Pair = param((5.0, 5.0), "viscous friction coefficient", "N.m.s/rad", "phys0")
    F_c: Pair = param((5.0, 5.0), "Coulomb friction torque", "N.m", "phys0")
    g: float = param(9.8, "gravitational acceleration", "m/s2", "phys0")
    J: Pair = param((0.5, 0.2), "motor inertia", "kg.m2", "phys")
    D_m: Pair = param((0.1, 0.02), "motor viscous damping", "N.m.s/rad", "phys0")
    k_p: Pair = param((2.0e4, 1.0e4), "joint (cable) stiffness", "N.m/rad", "phys")
    k_d: Pair = param((50.0, 40.0), "joint (cable) damping", "N.m.s/rad", "phys0")
    tau_d_amplitude: float = param(1.0, "amplitude of the disturbance tau_d on both joints", "N.m", "bounded")
    tau_d_frequency: float = param(math.pi / 2.0, "angular frequency of the disturbance tau_d", "rad/s", "bounded")
    q_0: Pair = param((-5.0 * DEG, -5.0 * DEG), "initial link position", "rad", "bounded")
    dq_0: Pair = param((60.0 * DEG, 60.0 * DEG), "initial link velocity", "rad/s", "bounded")
    theta_0: Pair = param((0.0, 0.0), "initial motor position", "rad", "bounded")
    dtheta_0: Pair = param((0.0, 0.0), "initial motor velocity", "rad/s", "bounded")
    n_substeps: int = param(4, "RK4 integrator sub-steps per communication step", "1", "int_pos")

    def __post_init__(self) -> None:
        validate_fields(self, "plant")
        require(self.n_substeps <= 10000, "plant", f"n_substeps = {self.n_substeps} must be <= 10000")
