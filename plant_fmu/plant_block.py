"""The helper object of the plant FMU ``CablePlant``: its variables over :class:`plant_fmu.dynamics.CablePlantModel`.

Only a mapping between FMI variables and the model; no model code here. The exchange rule is
:class:`fmu_support.continuous.ContinuousBlock`'s: inputs ``tau[i]`` are held constant over
each communication step (zero-order hold); the outputs are functions of the state and time
only (no direct feedthrough from ``tau``): after ``doStep(t, h)`` they are the values at
t + h. Steps on the run's grid are integrated from the grid's own points
(:class:`fmu_support.grid.CommunicationGrid`), whatever the importer's clock. The FMU state is
the model's state and counters. The FMI 2.0 wrapper (:mod:`plant_fmu.cable_plant_fmu`) and
the FMI 3.0 one (:mod:`plant_fmu.cable_plant_fmu3`) both create this block.
"""
from __future__ import annotations

import contextlib
import math

from fmu_support.block import Slave
from fmu_support.continuous import ContinuousBlock
from fmu_support.paramspec import replace_flat
from plant_fmu.dynamics import CablePlantModel
from plant_fmu.params import PlantParams

DESCRIPTION = ("Cable-driven 2-DOF flexible-joint manipulator (eqs. 1-3, 29-32): "
               "RK4 with sub-steps inside each communication step, torque held over the step")

INPUT_SPECS = (("tau", "motor torque, held constant over the communication step", "N.m"),)
OUTPUT_SPECS = (
    ("q", "link position", "rad"),
    ("dq", "link velocity", "rad/s"),
    ("ddq", "exact link acceleration from the model (diagnostics, e.g. the true H; not for the controller)", "rad/s2"),
    ("theta", "motor position", "rad"),
    ("dtheta", "motor velocity", "rad/s"),
    ("tau_j", "joint torque transmitted by the cable, eq. (3)", "N.m"),
)


class PlantBlock(ContinuousBlock):
    """The helper object of ``CablePlant``: the parameters of PlantParams, input tau, the outputs."""

    def __init__(self, slave: Slave) -> None:
        super().__init__(slave, DESCRIPTION)
        self.defaults = PlantParams()
        self.params = self.add_parameters(self.defaults)
        self.add_inputs(INPUT_SPECS)
        self.add_outputs(OUTPUT_SPECS, lambda base, i: [])
        self.build()
        self.evaluate()

    def build(self) -> None:
        self.model = CablePlantModel(replace_flat(self.defaults, self.params, "plant"))

    def evaluate(self) -> None:
        self.y[:] = self.model.outputs(self.t)

    def model_state(self) -> tuple[list[float], list[int]]:
        return self.model.get_state()

    def set_model_state(self, state: tuple[list[float], list[int]]) -> None:
        with contextlib.suppress(Exception):  # in initialization mode a value may not be allowed yet
            self.build()
        self.model.set_state(state)

    def advance(self, current_time: float, step_size: float) -> None:
        tau1, tau2 = self.x
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            raise ValueError(f"input tau = ({tau1!r}, {tau2!r}) N.m is not allowed: must be finite")
        # an importer's clock (libcosim: integer ns; fmpy's SSP runner: t += h) snapped to the run's grid
        t, h = self.grid.snap(current_time, step_size)
        self.y[:] = self.model.step(t, h, tau1, tau2)
        self.t = t + h
