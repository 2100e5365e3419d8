"""FMU plumbing shared by every FMU of cable-cosim: parameter specs and the PythonFMU slave helpers.

:mod:`fmu_support.paramspec` is FMI-free (the math packages use it); :mod:`fmu_support.slave`
imports PythonFMU and is used by the FMU wrappers only.
"""
