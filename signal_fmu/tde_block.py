"""The helper object of the FMU ``TdeDelay``: the TDE delayed-signal buffer.

A variable mapping only; the buffer is :class:`signal_fmu.tde_buffer.TdeBuffer`
(its docstring defines the signals). With this FMU any FMI master can close the loop
plant -> TDE buffer -> controller without our master.

Variables: inputs ``tau[i]`` (connect them to the same source as the plant's torque
input) and ``dq[i]`` (the plant's measured link velocity); outputs ``tau_delayed[i]``
and ``ddq_delayed[i]``; parameters ``n_L`` (L = n_L h, Integer >= 1) and
``sample_period`` (h; a communication step is h, n h or, at the end of a run, shorter).

Exchange semantics (:class:`fmu_support.sampled.SampledBlock`, like the controller FMUs):

- ``doStep(t_k, h)`` takes the sample k from the inputs present: ``tau`` = the torque
  the plant applies over [t_k, t_k + h] (in every coupling that value reaches the plant
  and this FMU from the same exchange) and ``dq`` = dq(t_k). It commits both to the buffer.
- The outputs are those of the last sample, held over the step, until new inputs are set:
  after ``doStep(t_k, h)`` they are the buffer's ``delayed(k)`` = (tau over
  [t_{k-n}, t_{k-n+1}], (dq(t_{k-n+1}) - dq(t_{k-n})) / h). Setting inputs starts the next
  sample: reading an output then evaluates ``delayed(k+1)`` with the ``dq`` input as
  dq(t_{k+1}) (``TdeBuffer.delayed_with``: nothing is committed). So a Gauss-Seidel
  master that sets dq(t_k) and reads gets exactly the master's TDE signals at t_k, and a
  Jacobi master, which reads after the step and sets afterwards, delivers delayed(k - 1)
  at t_k: one step later, like every signal in a Jacobi exchange.
- Direct feedthrough (ModelStructure): ``tau_delayed[i]`` and ``ddq_delayed[i]`` depend on
  ``dq[i]``: setting it moves both to the next sample (``ddq_delayed[i]`` also uses its value
  when n_L = 1, the default). Setting ``tau[i]`` changes no output: the torque is only
  committed by the step (it is delayed by n_L >= 1 samples). No algebraic loop arises: the
  plant's outputs do not depend on its inputs.
- Before any sample exists the outputs are 0 (the buffer's rest history).
- In Event Mode (FMI 3.0) the sample of t_k is taken at ``fmi3UpdateDiscreteStates``
  instead of the step (:class:`fmu_support.sampled.SampledBlock`): the same values.
- The FMI 2.0 wrapper (:mod:`signal_fmu.tde_delay_fmu`) and the FMI 3.0 one
  (:mod:`signal_fmu.tde_delay_fmu3`) both create this block.
- Inputs must be finite (:class:`fmu_support.sampled.SampledBlock`). The FMU state is the
  buffer and the sample counter.
"""
from __future__ import annotations

import math
from typing import Any

from fmu_support.block import Slave
from fmu_support.fmu_state import capture, restore
from fmu_support.sampled import SampledBlock
from signal_fmu.tde_buffer import TdeBuffer

DESCRIPTION = ("Time-delay estimation buffer: tau(t-L) and the backward-difference link acceleration at "
               "t-L, L = n_L h, from the applied torque and the measured link velocity")
INPUT_SPECS = (
    ("tau", "motor torque applied to the plant over the current step [t, t + h]", "N.m"),
    ("dq", "measured link velocity at the current communication point", "rad/s"),
)
OUTPUT_SPECS = (
    ("tau_delayed", "TDE: motor torque tau(t-L), the torque applied over [t-L, t-L+h]", "N.m"),
    ("ddq_delayed", "TDE: link acceleration at t-L, (dq(t-L+h) - dq(t-L)) / h", "rad/s2"),
)


class TdeBlock(SampledBlock):
    """The helper object of ``TdeDelay``: inputs (tau[1], tau[2], dq[1], dq[2]), sample k = ``self.k``."""

    OWNER = "TDE buffer"

    def __init__(self, slave: Slave) -> None:
        super().__init__(slave, DESCRIPTION)
        self.add_parameter("n_L", 1, "TDE delay L as a number of communication steps (L = n_L h); "
                                     "allowed: an integer >= 1", "1")
        self.add_sample_period("sample period h of the buffer; a communication step is h or n h (n samples), or "
                               "shorter at the end of a run; allowed: > 0")
        self.add_inputs(INPUT_SPECS)
        self.add_outputs(OUTPUT_SPECS, lambda base, i: [f"dq[{i}]"])
        self.reset()

    def build(self) -> None:
        n, h = self.parameters["n_L"], self.parameters["sample_period"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"TdeDelay parameter n_L = {n!r} is not allowed: must be an integer >= 1")
        if not (isinstance(h, float) and 0.0 < h < math.inf):
            raise ValueError(f"TdeDelay parameter sample_period = {h!r} is not allowed: must be finite and > 0")
        self.buffer = TdeBuffer(n, h)
        self.k = 0  # index of the current sample (= number of committed samples)

    def outputs(self) -> tuple[float, float, float, float]:
        return self.buffer.delayed_with(self.k, self.x[2], self.x[3])

    def model_state(self) -> tuple[int, dict[str, Any]]:
        return self.k, capture(self.buffer)

    def set_model_state(self, state: tuple[int, dict[str, Any]]) -> None:
        self.build()
        self.k, buffer = state
        restore(self.buffer, buffer)

    def commit(self) -> None:
        tau1, tau2, dq1, dq2 = self.x
        self.buffer.push_dq(self.k, dq1, dq2)
        self.buffer.push_tau(self.k, tau1, tau2)
        self.k += 1
