"""Reference trajectories qd, dqd, ddqd of the paper's two simulations.

- ``sine`` (simulation one): qd = A1 sin(w1 t) + A2 sin(w2 t) on both joints,
  A1 = A2 = 1 rad, w1 = pi/6, w2 = pi/8 rad/s, so qd(0) = 0 and
  dqd(0) = 7 pi / 24 rad/s (section 4.2).
- ``triangle`` (simulation two): the paper gives no amplitude or period; the
  defaults are amplitude 1 rad and period 8 s, rising from 0, on both joints.
  dqd = +-4 A / P and ddqd = 0 (the impulses of ddqd at the corners are left out).

Both are evaluated for a whole run at once on the sample times t_k = k h.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fmu_support.paramspec import param, validate_fields

Pair = tuple[float, float]


@dataclasses.dataclass(frozen=True)
class SineReference:
    """qd = amplitude_1 sin(omega_1 t) + amplitude_2 sin(omega_2 t), per joint."""

    amplitude_1: Pair = param((1.0, 1.0), "amplitude of the first sine", "rad")
    omega_1: Pair = param((math.pi / 6, math.pi / 6), "angular frequency of the first sine", "rad/s", "pos")
    amplitude_2: Pair = param((1.0, 1.0), "amplitude of the second sine", "rad")
    omega_2: Pair = param((math.pi / 8, math.pi / 8), "angular frequency of the second sine", "rad/s", "pos")

    def __post_init__(self) -> None:
        validate_fields(self, "reference")

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Array (len(t), 6): qd[1], qd[2], dqd[1], dqd[2], ddqd[1], ddqd[2]."""
        out = np.empty((len(t), 6))
        for i in range(2):
            a1, w1, a2, w2 = self.amplitude_1[i], self.omega_1[i], self.amplitude_2[i], self.omega_2[i]
            out[:, i] = a1 * np.sin(w1 * t) + a2 * np.sin(w2 * t)
            out[:, 2 + i] = a1 * w1 * np.cos(w1 * t) + a2 * w2 * np.cos(w2 * t)
            out[:, 4 + i] = -a1 * w1 * w1 * np.sin(w1 * t) - a2 * w2 * w2 * np.sin(w2 * t)
        return out


@dataclasses.dataclass(frozen=True)
class TriangleReference:
    """Triangle wave: offset + amplitude * tri(t / period + phase), rising from the offset at phase 0."""

    amplitude: Pair = param((1.0, 1.0), "amplitude (peak deviation from the offset)", "rad", "nonneg")
    period: Pair = param((8.0, 8.0), "period", "s", "pos")
    offset: Pair = param((0.0, 0.0), "offset (the value at phase 0)", "rad")
    phase: Pair = param((0.0, 0.0), "phase as a fraction of the period (0: at the offset, rising)", "1")

    def __post_init__(self) -> None:
        validate_fields(self, "reference")

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros((len(t), 6))
        for i in range(2):
            a, p, c = self.amplitude[i], self.period[i], self.offset[i]
            # u in [0, 1): 0 -> offset rising, 0.25 -> peak, 0.75 -> trough
            u = np.mod(t / p + self.phase[i], 1.0)
            shape = np.where(u < 0.25, 4 * u, np.where(u < 0.75, 2 - 4 * u, 4 * u - 4))
            slope = np.where((u < 0.25) | (u >= 0.75), 1.0, -1.0)
            out[:, i] = c + a * shape
            out[:, 2 + i] = slope * 4 * a / p
        return out


SCENARIOS = {"sine": SineReference, "triangle": TriangleReference}
#: the Reference FMU's value of its ``scenario`` parameter per scenario (1-based, in SCENARIOS order)
SCENARIO_CODES = {name: i + 1 for i, name in enumerate(SCENARIOS)}
REFERENCE_OUTPUTS = ("qd[1]", "qd[2]", "dqd[1]", "dqd[2]", "ddqd[1]", "ddqd[2]")
