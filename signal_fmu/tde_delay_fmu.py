"""PythonFMU wrapper ``TdeDelay``: the TDE delayed-signal buffer as an FMU.

A variable mapping only; the buffer is :class:`signal_fmu.tde_buffer.TdeBuffer`
(its docstring defines the signals). With this FMU any FMI master can close the loop
plant -> TDE buffer -> controller without our master.

Variables: inputs ``tau[i]`` (connect them to the same source as the plant's torque
input) and ``dq[i]`` (the plant's measured link velocity); outputs ``tau_delayed[i]``
and ``ddq_delayed[i]``; parameters ``n_L`` (L = n_L h, Integer >= 1) and
``sample_period`` (h; the communication step must equal it).

Exchange semantics (a sampled-data block, like the controller FMUs):

- ``doStep(t_k, h)`` takes the sample k from the inputs present: ``tau`` = the torque
  the plant applies over [t_k, t_k + h] (in every coupling that value reaches the plant
  and this FMU from the same exchange) and ``dq`` = dq(t_k). It commits both to the buffer.
- The outputs are those of the last sample, held over the step, until new inputs are set:
  after ``doStep(t_k, h)`` they are the buffer's ``delayed(k)`` = (tau over
  [t_{k-n}, t_{k-n+1}], (dq(t_{k-n+1}) - dq(t_{k-n})) / h). Setting inputs starts the next
  sample: reading an output then evaluates ``delayed(k+1)`` with the ``dq`` input as
  dq(t_{k+1}) (committing nothing). So a Gauss-Seidel master that sets dq(t_k) and reads
  gets exactly the master's TDE signals at t_k, and a Jacobi master, which reads after
  the step and sets afterwards, delivers delayed(k - 1) at t_k: one step later, like
  every signal in a Jacobi exchange.
- Direct feedthrough (ModelStructure): ``ddq_delayed[i]`` depends on ``dq[i]`` (it does
  when n_L = 1, the default; the static ModelStructure declares it for every n_L);
  ``tau_delayed[i]`` depends on no input (the torque is delayed by n_L >= 1 samples).
  No algebraic loop arises: the plant's outputs do not depend on its inputs.
- Before any sample exists the outputs are 0 (the buffer's rest history).
"""
import copy
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer

from fmu_support.slave import (
    init_support,
    install_fast_access,
    register_inputs,
    register_outputs,
    register_scalar_parameter,
    report_error,
    step_matches,
)
from signal_fmu.tde_buffer import TdeBuffer

INPUT_SPECS = (
    ("tau", "motor torque applied to the plant over the current step [t, t + h]", "N.m"),
    ("dq", "measured link velocity at the current communication point", "rad/s"),
)
OUTPUT_SPECS = (
    ("tau_delayed", "TDE: motor torque tau(t-L), the torque applied over [t-L, t-L+h]", "N.m"),
    ("ddq_delayed", "TDE: link acceleration at t-L, (dq(t-L+h) - dq(t-L)) / h", "rad/s2"),
)


class TdeDelay(Fmi2Slave):

    description = ("Time-delay estimation buffer: tau(t-L) and the backward-difference link acceleration at "
                   "t-L, L = n_L h, from the applied torque and the measured link velocity")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        init_support(self)
        self._n = [1]
        self.register_variable(Integer(
            "n_L", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description="TDE delay L as a number of communication steps (L = n_L h); allowed: an integer >= 1",
            getter=lambda: self._n[0], setter=lambda v: self._n.__setitem__(0, v)), nested=False)
        self.fmi_units["n_L"] = "1"
        self._par = {}
        register_scalar_parameter(
            self, self._par, "sample_period", 1e-3,
            "sample period h of the buffer; the communication step must equal it; allowed: > 0", "s")
        self._x = [0.0] * 4  # tau[1], tau[2], dq[1], dq[2]
        self._y = [0.0] * 4  # tau_delayed[1], tau_delayed[2], ddq_delayed[1], ddq_delayed[2]
        self._k = 0  # index of the current sample (= number of committed samples)
        self._dirty = False  # inputs set since the outputs were last evaluated
        self._buf = TdeBuffer(1, 1e-3)
        register_inputs(self, INPUT_SPECS, self._x, self._on_set)
        register_outputs(self, OUTPUT_SPECS, self._output,
                         lambda base, i: [f"dq[{i}]"] if base == "ddq_delayed" else [])
        install_fast_access(self)

    def _on_set(self):
        self._dirty = True

    def _output(self, j: int) -> float:
        if self._dirty and self.fmi_error is None:
            try:  # sample k with the dq input as dq(t_k), on a copy: nothing is committed
                probe = copy.deepcopy(self._buf)
                probe.push_dq(self._k, self._x[2], self._x[3])
                self._y[:] = probe.delayed(self._k)
            except Exception as exc:
                report_error(self, "evaluating the TDE buffer", exc)
            self._dirty = False
        return self._y[j]

    def exit_initialization_mode(self):
        try:
            n, h = self._n[0], self._par["sample_period"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ValueError(f"TdeDelay parameter n_L = {n!r} is not allowed: must be an integer >= 1")
            if not (isinstance(h, float) and 0.0 < h < math.inf):
                raise ValueError(f"TdeDelay parameter sample_period = {h!r} is not allowed: must be finite and > 0")
            self._buf = TdeBuffer(n, h)
            self._k = 0
            self._y[:] = (0.0, 0.0, 0.0, 0.0)
            self._dirty = True
        except Exception as exc:  # reported through the FMI logger; doStep then fails
            report_error(self, "exitInitializationMode", exc)

    def do_step(self, current_time, step_size):
        if self.fmi_error is not None:
            return False
        if not step_matches(self, step_size, self._buf.h, "TDE buffer"):
            return False
        if not all(map(math.isfinite, self._x)):
            bad = ", ".join(f"{n} = {v!r}" for n, v in zip(("tau[1]", "tau[2]", "dq[1]", "dq[2]"), self._x)
                            if not math.isfinite(v))
            return report_error(self, f"doStep at t = {current_time!r} s", ValueError(
                f"input {bad} is not allowed: inputs must be finite"))
        try:
            k = self._k
            self._buf.push_dq(k, self._x[2], self._x[3])
            self._buf.push_tau(k, self._x[0], self._x[1])
            self._y[:] = self._buf.delayed(k)  # held until new inputs are set
        except Exception as exc:
            return report_error(self, f"doStep at t = {current_time!r} s", exc)
        self._k = k + 1
        self._dirty = False
        return True
