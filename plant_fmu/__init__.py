"""The plant: a cable-driven 2-DOF flexible-joint manipulator, eqs. (1)-(3) and (29)-(32).

The model is that of "Adaptive PID-fractional-order nonsingular terminal sliding mode
control for cable-driven manipulators using time-delay estimation": eqs. (1)-(3) of
section 2, with the rigid part (29)-(32) and the constants of section 4.1.
:mod:`plant_fmu.dynamics` is the model and its integrator, :mod:`plant_fmu.params` its
parameters, both free of FMI; :mod:`plant_fmu.plant_block` maps them onto FMI variables, and
:mod:`plant_fmu.cable_plant_fmu` (FMI 2.0) and :mod:`plant_fmu.cable_plant_fmu3` (FMI 3.0) are
the FMU ``CablePlant``.
"""
from .dynamics import CablePlantModel
from .params import PlantParams

__all__ = ["PlantParams", "CablePlantModel"]
