"""PythonFMU wrapper ``Reference``: the reference trajectories qd, dqd, ddqd as an FMU.

A variable mapping only; the trajectories are :class:`signal_fmu.reference.SineReference`
and :class:`signal_fmu.reference.TriangleReference`. With this FMU any FMI master can
feed the controller FMUs (the project's own master evaluates the same classes directly).

- Parameter ``scenario`` (Integer) selects the trajectory: 1 = sine (simulation one),
  2 = triangle (simulation two); the codes follow the order of
  :data:`signal_fmu.reference.SCENARIOS`. Every parameter of both dataclasses is a
  parameter of the FMU (``amplitude_1[1]`` ... for the sine, ``amplitude[1]`` ... for
  the triangle); only those of the selected scenario are used.
- No inputs. The outputs are functions of time only (no direct feedthrough): after
  ``setupExperiment(t0)`` they are the values at t0 (in initialization mode they follow
  the parameters as they are set, as InitialUnknowns declares), after ``doStep(t, h)``
  the values at t + h. So a Jacobi master that reads the outputs after the step at t_{k-1}
  gives the controller the reference at t_k, the instant of the plant outputs it reads
  with it.
- Time on the communication grid (:class:`fmu_support.slave.CommunicationGrid`):
  importers keep time in different ways (our master: t_k = k h; libcosim: integer nanoseconds converted to
  seconds, so t_k and t_{k+1} - t_k differ from k h and h in the last bits; fmpy's SSP
  runner: t += h). The FMU takes the first step size as the nominal step h0 and, while
  the communication points stay within 1e-7 h0 of the grid t0 + k h0, evaluates at
  exactly t0 + k h0: bit for bit the values our master computes, whatever the importer.
"""
import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer

from fmu_support.paramspec import replace_flat
from fmu_support.slave import (
    CommunicationGrid,
    init_support,
    install_fast_access,
    register_outputs,
    register_parameters,
    report_error,
)
from signal_fmu.reference import REFERENCE_OUTPUTS, SCENARIOS, SineReference, TriangleReference

#: FMI value of the ``scenario`` parameter per scenario name (1-based, in SCENARIOS order)
SCENARIO_CODES = {name: i + 1 for i, name in enumerate(SCENARIOS)}
OUTPUT_SPECS = (
    ("qd", "desired link position", "rad"),
    ("dqd", "desired link velocity", "rad/s"),
    ("ddqd", "desired link acceleration", "rad/s2"),
)
assert tuple(f"{b}[{i}]" for b, _, _ in OUTPUT_SPECS for i in (1, 2)) == REFERENCE_OUTPUTS


class Reference(Fmi2Slave):

    description = ("Reference trajectories qd, dqd, ddqd of the paper's simulations "
                   "(scenario 1: sum of two sines, scenario 2: triangle wave); outputs are functions of time")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        init_support(self)
        self._codes = {code: name for name, code in SCENARIO_CODES.items()}
        self._scenario = [SCENARIO_CODES["sine"]]
        self.register_variable(Integer(
            "scenario", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description="trajectory: " + ", ".join(f"{c} = {n}" for n, c in SCENARIO_CODES.items())
                        + f"; allowed: one of {', '.join(map(str, self._codes))}",
            getter=lambda: self._scenario[0], setter=lambda v: self._scenario.__setitem__(0, v)), nested=False)
        self.fmi_units["scenario"] = "1"
        self._defaults = {"sine": SineReference(), "triangle": TriangleReference()}
        assert set(self._defaults) == set(SCENARIOS)
        self._par = {name: register_parameters(self, d) for name, d in self._defaults.items()}
        self._ref = self._defaults["sine"]
        self._t = 0.0
        self._grid = CommunicationGrid(0.0)
        self._initializing = True  # until exitInitializationMode: outputs follow the parameters
        self._y = [0.0] * len(REFERENCE_OUTPUTS)
        register_outputs(self, OUTPUT_SPECS, self._output, lambda base, i: [])
        install_fast_access(self)
        self._evaluate()

    def _selected(self):
        """The trajectory of the current parameter values (raises ParameterError/ValueError)."""
        code = self._scenario[0]
        if code not in self._codes:
            raise ValueError(f"reference parameter scenario = {code!r} is not allowed: must be one of "
                             + ", ".join(f"{c} ({n})" for c, n in self._codes.items()))
        name = self._codes[code]
        return replace_flat(self._defaults[name], self._par[name], "reference")

    def _evaluate(self) -> None:
        self._y[:] = self._ref.evaluate(np.array([self._t]))[0].tolist()

    def _output(self, k: int) -> float:
        if self._initializing:
            try:
                self._ref = self._selected()
            except Exception:  # a bad value is reported by exitInitializationMode
                pass
            self._evaluate()
        return self._y[k]

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t = float(start_time)
        self._grid = CommunicationGrid(self._t)
        self._evaluate()

    def exit_initialization_mode(self):
        self._initializing = False
        try:
            self._ref = self._selected()
            self._evaluate()
        except Exception as exc:  # reported through the FMI logger; doStep then fails
            report_error(self, "exitInitializationMode", exc)

    def do_step(self, current_time, step_size):
        if self.fmi_error is not None:
            return False
        try:
            self._t = self._grid.end_of_step(current_time, step_size)
            self._evaluate()
        except Exception as exc:
            return report_error(self, f"doStep at t = {current_time!r} s", exc)
        return True
