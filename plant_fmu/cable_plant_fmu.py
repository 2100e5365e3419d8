"""PythonFMU wrapper of the plant: FMI 2.0 co-simulation FMU ``CablePlant``.

Only a mapping between FMI variables and :mod:`plant_fmu.dynamics`; no model
code here. Inputs ``tau[i]`` are held constant over each communication step
(zero-order hold). Outputs are functions of the state and time only (no direct
feedthrough from ``tau``): after ``doStep(t, h)`` they are the values at t + h.
"""
import math

from pythonfmu import Fmi2Slave

from fmu_support.paramspec import replace_flat
from fmu_support.slave import (
    CommunicationGrid,
    init_support,
    install_fast_access,
    register_inputs,
    register_outputs,
    register_parameters,
    report_error,
)
from plant_fmu.dynamics import CablePlantModel
from plant_fmu.params import PlantParams

INPUT_SPECS = (("tau", "motor torque, held constant over the communication step", "N.m"),)
OUTPUT_SPECS = (
    ("q", "link position", "rad"),
    ("dq", "link velocity", "rad/s"),
    ("ddq", "exact link acceleration from the model (diagnostics, e.g. the true H; not for the controller)", "rad/s2"),
    ("theta", "motor position", "rad"),
    ("dtheta", "motor velocity", "rad/s"),
    ("tau_j", "joint torque transmitted by the cable, eq. (3)", "N.m"),
)


class CablePlant(Fmi2Slave):

    description = ("Cable-driven 2-DOF flexible-joint manipulator of Wang et al. (eqs. 1-3, 29-32): "
                   "RK4 with sub-steps inside each communication step, torque held over the step")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        init_support(self)
        self._defaults = PlantParams()
        self._par = register_parameters(self, self._defaults)
        self._tau = [0.0, 0.0]
        register_inputs(self, INPUT_SPECS, self._tau)
        self._plant = CablePlantModel(self._defaults)
        self._t = 0.0
        self._y = self._plant.outputs(0.0)
        self._grid = CommunicationGrid(0.0)
        self._initializing = True  # until exitInitializationMode the outputs follow the parameters
        register_outputs(self, OUTPUT_SPECS, self._output, lambda base, i: [], values=self._y,
                         refresh=self._refresh_initial)
        install_fast_access(self)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t = float(start_time)
        self._grid = CommunicationGrid(self._t)

    def _refresh_initial(self):
        if self._initializing:  # initial outputs (InitialUnknowns) from the parameters as set so far
            try:
                self._y[:] = CablePlantModel(replace_flat(self._defaults, self._par, "plant")).outputs(self._t)
            except Exception:  # a bad value is reported by exitInitializationMode
                pass

    def _output(self, k):
        self._refresh_initial()
        return self._y[k]

    def exit_initialization_mode(self):
        self._initializing = False
        try:
            self._plant = CablePlantModel(replace_flat(self._defaults, self._par, "plant"))
            self._y[:] = self._plant.outputs(self._t)
        except Exception as exc:  # reported through the FMI logger; doStep then fails
            report_error(self, "exitInitializationMode", exc)

    def do_step(self, current_time, step_size):
        if self.fmi_error is not None:
            return False
        tau1, tau2 = self._tau
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            return report_error(self, f"doStep at t = {current_time!r} s", ValueError(
                f"input tau = ({tau1!r}, {tau2!r}) N.m is not allowed: must be finite"))
        try:
            # an importer's clock (libcosim: integer ns; fmpy's SSP runner: t += h) snapped to the run's grid
            current_time, step_size = self._grid.snap(current_time, step_size)
            self._plant.step(current_time, step_size, tau1, tau2)
            self._t = current_time + step_size
            self._y[:] = self._plant.outputs(self._t)
        except Exception as exc:
            return report_error(self, f"doStep at t = {current_time!r} s", exc)
        return True
