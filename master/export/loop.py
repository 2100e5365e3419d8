"""The closed loop as other FMI tools run it: four FMUs, their connections and their parameter values.

The components are ``reference`` (Reference.fmu), ``tde`` (TdeDelay.fmu), ``controller`` and
``plant`` (CablePlant.fmu), connected as::

    reference.{qd,dqd,ddqd}[i] -> controller.{qd,dqd,ddqd}[i]
    plant.{q,dq}[i]            -> controller.{q,dq}[i]
    plant.dq[i]                -> tde.dq[i]
    controller.tau[i]          -> plant.tau[i], tde.tau[i]
    tde.{tau,ddq}_delayed[i]   -> controller.{tau,ddq}_delayed[i]

An engine that steps this graph in Jacobi order gives ``cable-cosim run --coupling jacobi``
(``docs/other_tools.md`` gives each engine's timing). The FMUs are those of the run's FMI version
(``RunSpec.fmi_version``: the FMI 2.0 FMUs, or the FMI 3.0 ones of the FMU folder's ``fmi3``), whose
variables have the same names.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from controller_fmu.base import INPUT_NAMES
from signal_fmu.reference import REFERENCE_OUTPUTS

from ..config import RunSpec
from ..cosim import PLANT_OUTPUTS, TDE_OUTPUTS

#: component (instance) names, in the archive's order; they are also our master's CSV prefixes
COMPONENTS = ("reference", "tde", "controller", "plant")
#: the SSP 1.0 type (of connectors and parameters) of each FMI 2.0 and FMI 3.0 variable type
SSP_TYPES = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer",
             **{f"{u}Int{n}": "Integer" for u in ("", "U") for n in (8, 16, 32, 64)},
             "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration"}


def _pairs(base: str) -> list[str]:
    return [f"{base}[1]", f"{base}[2]"]


def connections() -> list[tuple[str, str, str, str]]:
    """Every connection of the loop: (start component, start connector, end component, end connector)."""
    out = []
    for base in ("qd", "dqd", "ddqd"):
        out += [("reference", v, "controller", v) for v in _pairs(base)]
    for base in ("q", "dq"):
        out += [("plant", v, "controller", v) for v in _pairs(base)]
    out += [("plant", v, "tde", v) for v in _pairs("dq")]
    out += [("controller", v, "plant", v) for v in _pairs("tau")]
    out += [("controller", v, "tde", v) for v in _pairs("tau")]
    for base in ("tau_delayed", "ddq_delayed"):
        out += [("tde", v, "controller", v) for v in _pairs(base)]
    assert sorted(c[3] for c in out if c[2] == "controller") == sorted(INPUT_NAMES)  # every input, once
    return out


@dataclasses.dataclass(frozen=True)
class LoopSpec:
    """What an exported loop contains: the run, the FMU of each component and every parameter value.

    Every parameter is bound (:meth:`master.config.RunSpec.start_values`), so that the loop reproduces the
    run even with FMUs whose defaults differ.
    """

    spec: RunSpec
    fmu_dir: Path  # the FMU folder (FMI 3.0: its subfolder fmi3)

    @property
    def fmus(self) -> dict[str, str]:
        """component -> model identifier"""
        return {"reference": "Reference", "tde": "TdeDelay", "controller": self.spec.controller_spec.fmu,
                "plant": "CablePlant"}

    @property
    def parameters(self) -> dict[str, dict[str, float | int]]:
        """component -> {FMI name: value}"""
        return self.spec.start_values()

    @property
    def stem(self) -> str:
        return f"{self.spec.scenario}_{self.spec.controller}"

    def build(self, log: Callable[[str], None] | None = None) -> dict[str, Path]:
        """component -> the path of its FMU of the run's FMI version, built into ``fmu_dir`` (FMI 3.0: its
        subfolder ``fmi3``) if missing or stale."""
        from ..builder.fmus import build_all
        from ..builder.layout import fmu_folder

        version = self.spec.fmi_version
        paths = build_all(fmu_folder(self.fmu_dir, version), names=set(self.fmus.values()), log=log,
                          fmi_version=version)
        return {comp: paths[mid] for comp, mid in self.fmus.items()}


def recorded_signals(spec: LoopSpec) -> list[tuple[str, str]]:
    """(component, variable) of every signal our master records, in its CSV column order."""
    law = spec.spec.controller_spec.law
    return ([("reference", v) for v in REFERENCE_OUTPUTS] + [("plant", v) for v in PLANT_OUTPUTS]
            + [("tde", v) for v in TDE_OUTPUTS] + [("controller", v) for v in law.output_names()])


def start_value_text(value: float | int, fmi_type: str | None = None) -> str:
    """A parameter value as SSV/start-value text: an integer for integer variables (FMI 2.0 ``Integer``, FMI 3.0
    ``Int32``, ...), repr (round trip) for floating-point ones."""
    if fmi_type:
        integer = SSP_TYPES.get(fmi_type) == "Integer"
    else:
        integer = isinstance(value, int) and not isinstance(value, bool)
    return str(int(value)) if integer else repr(float(value))
