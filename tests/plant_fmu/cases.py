"""Plant test cases shared by tests/plant_fmu and benchmarks/plant_reversal_accuracy.py.

Initial states and torque sequences (one torque pair per communication step of
``H``), and runners that step :class:`~plant_fmu.CablePlantModel` through them.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TypeAlias

import numpy as np

from plant_fmu import CablePlantModel, PlantParams
from tests.oracles.plant import H, gravity

RESTART_STEP = 100  # t = 0.1 s: after the violent start, just before link 2's long stick

#: a test case: (initial state, torque pair per communication step)
Case: TypeAlias = tuple[list[float], list[tuple[float, float]]]


def initial_state(p: PlantParams) -> list[float]:
    """The state CablePlantModel.reset() sets (Table 1: q(0) = -5 deg, theta(0) = 0, ...)."""
    return [p.q_0[0], p.q_0[1], p.dq_0[0], p.dq_0[1], p.theta_0[0], p.theta_0[1], p.dtheta_0[0], p.dtheta_0[1]]


def reversal_profile(p: PlantParams, n_steps: int = 5000) -> list[tuple[float, float]]:
    """Open-loop torque per 1 ms step: half the gravity torque at q(0) plus sinusoids.

    With the paper's initial state this lets the arm sink from near-horizontal and
    swing: in 5 s both links reverse several times, and link 2 (small inertia) also
    sticks for long stretches. Only a function of t_k, so the reference and the
    plant see the same sequence.
    """
    g0 = gravity(p, *p.q_0)
    return [(0.5 * g0[0] + 15.0 * math.sin(2.0 * math.pi * k * H), 0.5 * g0[1] + 8.0 * math.sin(4.4 * k * H))
            for k in range(n_steps)]


def _smooth_cases() -> dict[str, Case]:
    p = PlantParams()
    # (a) the paper's initial state (theta(0) = 0, q(0) = -5 deg: an initial spring
    # torque k_p1 * 5 deg = 1745 N.m and 873 N.m; README, decision 7), tau = 0. The
    # links keep moving forward for about 30 ms before the first reversal.
    x_a = initial_state(p)
    paper = (x_a, [(0.0, 0.0)] * 30)
    # (b) an arm moving through gravity, springs pre-loaded by G(q), torque
    # feeding friction and gravity along the nominal motion plus sinusoids: 0.5 s.
    q, dq = (0.3, -0.4), (1.5, -2.0)
    g = gravity(p, *q)
    x_b = [q[0], q[1], dq[0], dq[1], q[0] + g[0] / p.k_p[0], q[1] + g[1] / p.k_p[1], dq[0], dq[1]]
    taus: list[tuple[float, float]] = []
    for k in range(500):
        t = k * H
        gk = gravity(p, q[0] + dq[0] * t, q[1] + dq[1] * t)
        taus.append((gk[0] + p.F_v[0] * dq[0] + p.F_c[0] + 5.0 * math.sin(7.0 * t),
                     gk[1] + p.F_v[1] * dq[1] - p.F_c[1] + 2.0 * math.sin(5.0 * t)))
    moving = (x_b, taus)
    return {"paper_initial_state": paper, "moving_arm": moving}


#: stretches without a velocity reversal: name -> (initial state, torques)
SMOOTH_CASES = _smooth_cases()


def equilibrium(p: PlantParams, q: tuple[float, float] = (0.3, -0.4)) -> tuple[list[float], tuple[float, float]]:
    """Rest state at q with the springs holding G(q), and the torque G(q) that keeps it."""
    g = gravity(p, *q)
    x0 = [q[0], q[1], 0.0, 0.0, q[0] + g[0] / p.k_p[0], q[1] + g[1] / p.k_p[1], 0.0, 0.0]
    return x0, g


def direction_changes(modes_col: np.ndarray) -> int:
    """Reversals in a column of friction modes (stick phases in between do not count)."""
    moving = [m for m in modes_col if m != 0]
    return sum(1 for a, b in zip(moving, moving[1:]) if a != b)


def run_plant(params: PlantParams, x0: Sequence[float], taus: Sequence[tuple[float, float]], n: int | None = None,
              k_offset: int = 0) -> np.ndarray:
    """States at t_k = (k_offset + k) h, k = 0..len(taus), tau held over each step; shape (N + 1, 8)."""
    if n is not None:
        params = dataclasses.replace(params, n_substeps=n)
    plant = CablePlantModel(params)
    plant.state = [float(v) for v in x0]
    out = [list(plant.state)]
    for k, (t1, t2) in enumerate(taus):
        plant.step((k_offset + k) * H, H, t1, t2)
        out.append(plant.state)
    return np.array(out)


def run_plant_modes(params: PlantParams, x0: Sequence[float], taus: Sequence[tuple[float, float]],
                    n: int | None = None) -> tuple[np.ndarray, np.ndarray, CablePlantModel]:
    """(states, friction modes) at t_k = k h, and the plant (for its friction_stats)."""
    if n is not None:
        params = dataclasses.replace(params, n_substeps=n)
    plant = CablePlantModel(params)
    plant.state = [float(v) for v in x0]
    xs, ms = [list(plant.state)], [plant.friction_modes(0.0)]
    for k, (t1, t2) in enumerate(taus):
        plant.step(k * H, H, t1, t2)
        xs.append(plant.state)
        ms.append(plant.friction_modes((k + 1) * H))
    return np.array(xs), np.array(ms), plant
