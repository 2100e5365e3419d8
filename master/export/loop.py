"""The closed loop as other FMI tools run it: four FMUs, their connections and their parameter values.

The components are ``reference`` (Reference.fmu), ``tde`` (TdeDelay.fmu), ``controller`` and
``plant`` (CablePlant.fmu), connected as::

    reference.{qd,dqd,ddqd}[i] -> controller.{qd,dqd,ddqd}[i]
    plant.{q,dq}[i]            -> controller.{q,dq}[i]
    plant.dq[i]                -> tde.dq[i]
    controller.tau[i]          -> plant.tau[i], tde.tau[i]
    tde.{tau,ddq}_delayed[i]   -> controller.{tau,ddq}_delayed[i]

An engine that steps this graph in Jacobi order gives ``cable-cosim run --coupling jacobi``
(``docs/other_tools.md`` gives each engine's timing).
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
    fmu_dir: Path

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
        """component -> the path of its FMU, built into ``fmu_dir`` if missing or stale."""
        from ..builder.fmus import build_all

        paths = build_all(self.fmu_dir, names=set(self.fmus.values()), log=log)
        return {comp: paths[mid] for comp, mid in self.fmus.items()}


def recorded_signals(spec: LoopSpec) -> list[tuple[str, str]]:
    """(component, variable) of every signal our master records, in its CSV column order."""
    law = spec.spec.controller_spec.law
    return ([("reference", v) for v in REFERENCE_OUTPUTS] + [("plant", v) for v in PLANT_OUTPUTS]
            + [("tde", v) for v in TDE_OUTPUTS] + [("controller", v) for v in law.output_names()])


def start_value_text(value: float | int, fmi_type: str | None = None) -> str:
    """A parameter value as SSV/start-value text: an integer for Integer variables, repr (round trip) for Reals."""
    integer = fmi_type == "Integer" if fmi_type else isinstance(value, int) and not isinstance(value, bool)
    return str(int(value)) if integer else repr(float(value))
