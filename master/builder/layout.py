"""What the FMUs are built from: their wrapper scripts and the packages each one carries.

The plant, the reference and the TDE buffer are the project's own FMUs; every controller
of the registry (:mod:`master.registry`) adds the FMU its ControllerSpec names, built from
its wrapper script. An FMU carries the wrapper's package and every package of the project
or of a plugin that its modules import, transitively (a plugin law carries
``controller_fmu`` and ``fmu_support``), so that it is self-contained.
"""
from __future__ import annotations

import dataclasses
import functools
import re
from pathlib import Path

import controller_fmu
import fmu_support
import plant_fmu
import signal_fmu

from ..registry import controllers

#: the project's packages an FMU can carry: name -> folder
PROJECT_PACKAGES: dict[str, Path] = {p.__name__: Path(p.__file__).resolve().parent  # type: ignore[arg-type]
                                     for p in (plant_fmu, controller_fmu, signal_fmu, fmu_support)}
#: a package's fast form; the FMU also carries its compiled extension when numba can build it (master.builder.kernels)
KERNELS = "kernels.py"


#: the FMI versions the build makes FMUs of (``cable-cosim build --fmi``)
FMI_VERSIONS = (2, 3)


def fmu_folder(fmu_dir: Path | str, fmi_version: int) -> Path:
    """Where the FMUs of an FMI version are: ``fmu_dir`` for FMI 2.0, its subfolder ``fmi3`` for FMI 3.0."""
    return Path(fmu_dir) if fmi_version == 2 else Path(fmu_dir) / f"fmi{fmi_version}"


@dataclasses.dataclass(frozen=True)
class FmuSpec:
    """One FMU to build: its model identifier, its wrapper script, whether its step may vary, its FMI version.

    FMI 2.0 FMUs are built with PythonFMU from ``*_fmu.py`` wrappers, FMI 3.0 ones with PythonFMU3 from
    ``*_fmu3.py`` wrappers over the same blocks.
    """

    model_identifier: str
    script: Path
    variable_step: bool  # canHandleVariableCommunicationStepSize
    fmi_version: int = 2

    @property
    def filename(self) -> str:
        return f"{self.model_identifier}.fmu"

    @property
    def package(self) -> str:
        """The wrapper's package (the folder name of its script)."""
        return self.script.parent.name


def fmu_specs(fmi_version: int = 2) -> dict[str, FmuSpec]:
    """Every FMU of an FMI version: the plant, one per controller FMU of the registry (in table order), the
    reference, the TDE buffer. A controller without a wrapper for that version (a plugin with no ``*_fmu3.py``)
    has none: :func:`without_wrapper` names them."""
    suffix = "" if fmi_version == 2 else str(fmi_version)
    plant, signal = PROJECT_PACKAGES["plant_fmu"], PROJECT_PACKAGES["signal_fmu"]
    specs = [FmuSpec("CablePlant", plant / f"cable_plant_fmu{suffix}.py", True, fmi_version)]
    for spec in controllers().values():
        script = spec.wrapper_for(fmi_version)
        if script is not None and all(s.model_identifier != spec.fmu for s in specs):
            specs.append(FmuSpec(spec.fmu, script.resolve(), False, fmi_version))
    specs += [FmuSpec("Reference", signal / f"reference_fmu{suffix}.py", True, fmi_version),
              FmuSpec("TdeDelay", signal / f"tde_delay_fmu{suffix}.py", False, fmi_version)]
    return {s.model_identifier: s for s in specs}


def without_wrapper(fmi_version: int) -> list[str]:
    """The controllers of the registry that have no FMU wrapper for FMI ``fmi_version``."""
    return [name for name, spec in controllers().items() if spec.wrapper_for(fmi_version) is None]


def packages() -> dict[str, Path]:
    """Every package an FMU can carry, the project's and the plugins': name -> folder."""
    out = dict(PROJECT_PACKAGES)
    for spec in fmu_specs().values():
        out.setdefault(spec.package, spec.script.parent)
    return out


def carried(spec: FmuSpec) -> list[str]:
    """The packages ``spec``'s FMU carries: the wrapper's package first, then those its modules import (sorted)."""
    known = packages()
    found, todo = {spec.package}, [spec.package]
    while todo:
        for name in _imported(known[todo.pop()], frozenset(known)):
            if name not in found:
                found.add(name)
                todo.append(name)
    return [spec.package] + sorted(found - {spec.package})


_STRINGS = re.compile(r'""".*?"""|\'\'\'.*?\'\'\'', re.S)
_IMPORT = re.compile(r"^[ \t]*(?:from[ \t]+([A-Za-z_]\w*)[\w.]*[ \t]+import\b|import[ \t]+([A-Za-z_]\w*))", re.M)


@functools.cache
def _imported(folder: Path, known: frozenset[str]) -> frozenset[str]:
    """The packages of ``known`` that the modules in ``folder`` import (absolute imports, at any depth; text in
    triple quotes, such as a docstring's example, is not read)."""
    names: set[str] = set()
    for f in folder.glob("*.py"):
        code = _STRINGS.sub("", f.read_text())
        names.update(a or b for a, b in _IMPORT.findall(code))
    return frozenset(names & known)
