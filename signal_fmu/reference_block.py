"""The helper object of the FMU ``Reference``: the reference trajectories qd, dqd, ddqd.

A variable mapping only; the trajectories are :class:`signal_fmu.reference.SineReference`
and :class:`signal_fmu.reference.TriangleReference`. With this FMU any FMI master can
feed the controller FMUs (the project's own master evaluates the same classes directly).

- Parameter ``scenario`` (Integer) selects the trajectory: 1 = sine (simulation one),
  2 = triangle (simulation two); the codes follow the order of
  :data:`signal_fmu.reference.SCENARIOS`. Every parameter of both dataclasses is a
  parameter of the FMU (``amplitude_1[1]`` ... for the sine, ``amplitude[1]`` ... for
  the triangle); only those of the selected scenario are used.
- No inputs. The exchange rule is :class:`fmu_support.continuous.ContinuousBlock`'s: the
  outputs are functions of time only (no direct feedthrough): after
  ``setupExperiment(t0)`` they are the values at t0 (in initialization mode they follow
  the parameters as they are set, as InitialUnknowns declares), after ``doStep(t, h)``
  the values at t + h. So a Jacobi master that reads the outputs after the step at t_{k-1}
  gives the controller the reference at t_k, the instant of the plant outputs it reads
  with it.
- The FMI 2.0 wrapper (:mod:`signal_fmu.reference_fmu`) and the FMI 3.0 one
  (:mod:`signal_fmu.reference_fmu3`) both create this block.
- Time on the communication grid (:class:`fmu_support.grid.CommunicationGrid`):
  importers keep time in different ways (our master: t_k = k h; libcosim: integer nanoseconds converted to
  seconds, so t_k and t_{k+1} - t_k differ from k h and h in the last bits; fmpy's SSP
  runner: t += h). The FMU takes the first step size as the nominal step h0 and, while
  the communication points stay within 1e-7 h0 of the grid t0 + k h0, evaluates at
  exactly t0 + k h0: bit for bit the values our master computes, whatever the importer.
"""
from __future__ import annotations

import contextlib

import numpy as np

from fmu_support.block import Slave
from fmu_support.continuous import ContinuousBlock
from fmu_support.paramspec import replace_flat
from signal_fmu.reference import REFERENCE_OUTPUTS, SCENARIO_CODES, SCENARIOS, SineReference, TriangleReference

DESCRIPTION = ("Reference trajectories qd, dqd, ddqd of the paper's simulations "
               "(scenario 1: sum of two sines, scenario 2: triangle wave); outputs are functions of time")
OUTPUT_SPECS = (
    ("qd", "desired link position", "rad"),
    ("dqd", "desired link velocity", "rad/s"),
    ("ddqd", "desired link acceleration", "rad/s2"),
)
assert tuple(f"{b}[{i}]" for b, _, _ in OUTPUT_SPECS for i in (1, 2)) == REFERENCE_OUTPUTS


class ReferenceBlock(ContinuousBlock):
    """The helper object of ``Reference``: parameter ``scenario``, both trajectories' parameters, the outputs."""

    def __init__(self, slave: Slave) -> None:
        super().__init__(slave, DESCRIPTION)
        self.codes = {code: name for name, code in SCENARIO_CODES.items()}
        self.add_parameter("scenario", SCENARIO_CODES["sine"],
                           "trajectory: " + ", ".join(f"{c} = {n}" for n, c in SCENARIO_CODES.items())
                           + f"; allowed: one of {', '.join(map(str, self.codes))}", "1")
        self.defaults = {"sine": SineReference(), "triangle": TriangleReference()}
        assert set(self.defaults) == set(SCENARIOS)
        self.params = {name: self.add_parameters(d) for name, d in self.defaults.items()}
        self.add_outputs(OUTPUT_SPECS, lambda base, i: [])
        self.build()
        self.evaluate()

    def build(self) -> None:
        code = self.parameters["scenario"]
        if code not in self.codes:
            raise ValueError(f"reference parameter scenario = {code!r} is not allowed: must be one of "
                             + ", ".join(f"{c} ({n})" for c, n in self.codes.items()))
        name = self.codes[code]
        self.reference = replace_flat(self.defaults[name], self.params[name], "reference")

    def evaluate(self) -> None:
        self.y[:] = self.reference.evaluate(np.array([self.t]))[0].tolist()

    def set_model_state(self, state: object) -> None:
        with contextlib.suppress(Exception):  # in initialization mode a value may not be allowed yet
            self.build()

    def advance(self, current_time: float, step_size: float) -> None:
        self.t = self.grid.end_of_step(current_time, step_size)
        self.evaluate()
