"""Build the project's FMUs with PythonFMU and complete their modelDescription.xml.

PythonFMU 0.7.0 writes a modelDescription that ``fmpy validate`` rejects and
that misleads importers: no ModelStructure/InitialUnknowns, no output
dependencies (OMSimulator then reports a false algebraic loop) and no units.
After PythonFMU has built an FMU we therefore rewrite its modelDescription:

- ``UnitDefinitions`` with SI base-unit exponents, and a ``unit`` on every Real;
- ``ModelStructure/Outputs`` with the true direct dependencies: the plant's
  outputs depend on no input (they are functions of the state), each
  controller output depends on its own joint's inputs;
- ``ModelStructure/InitialUnknowns`` for every output (initial="calculated");
- a build stamp (hash of the sources) in ``resources/cable_cosim_build.json``
  so that stale FMUs are rebuilt.

Units and dependencies are those the wrapper's helper object records
(``slave.block.units``, ``slave.block.dependencies``, see :mod:`fmu_support.slave`):
the build instantiates the wrapper class in this process to read them. Each FMU
carries a copy of its own package and of ``fmu_support`` under ``resources/``;
PythonFMU prepends that folder to ``sys.path``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import os
import re
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import controller_fmu
import fmu_support
import plant_fmu
import signal_fmu
from master import native

if TYPE_CHECKING:
    from fmu_support.slave import Block

PLANT_DIR = Path(plant_fmu.__file__).resolve().parent
CONTROLLER_DIR = Path(controller_fmu.__file__).resolve().parent
SIGNAL_DIR = Path(signal_fmu.__file__).resolve().parent
SUPPORT_DIR = Path(fmu_support.__file__).resolve().parent
PACKAGE_DIRS = (PLANT_DIR, CONTROLLER_DIR, SIGNAL_DIR, SUPPORT_DIR)
BUILD_STAMP = "resources/cable_cosim_build.json"
BUILD_FORMAT = 1


@dataclasses.dataclass(frozen=True)
class FmuSpec:
    model_identifier: str
    script: Path
    variable_step: bool  # canHandleVariableCommunicationStepSize

    @property
    def filename(self) -> str:
        return f"{self.model_identifier}.fmu"


FMUS: dict[str, FmuSpec] = {
    "CablePlant": FmuSpec("CablePlant", PLANT_DIR / "cable_plant_fmu.py", True),
    "PidFontsm": FmuSpec("PidFontsm", CONTROLLER_DIR / "pid_fontsm_fmu.py", False),
    "PidNftsm": FmuSpec("PidNftsm", CONTROLLER_DIR / "pid_nftsm_fmu.py", False),
    "Pid": FmuSpec("Pid", CONTROLLER_DIR / "pid_fmu.py", False),
    "TdeSmc": FmuSpec("TdeSmc", CONTROLLER_DIR / "tde_smc_fmu.py", False),
    "Reference": FmuSpec("Reference", SIGNAL_DIR / "reference_fmu.py", True),
    "TdeDelay": FmuSpec("TdeDelay", SIGNAL_DIR / "tde_delay_fmu.py", False),
}

# --------------------------------------------------------------------- units
_BASE = {  # symbol -> SI base-unit exponents (FMI 2.0 BaseUnit attributes)
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1}, "A": {"A": 1}, "K": {"K": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}


def base_unit(unit: str) -> dict[str, int]:
    """Exponents of a unit written as 'N.m.s/rad', 'rad/s2', 'kg.m2', '1', '1/s', 'N.m/(rad.s)'."""
    exps: dict[str, int] = {}
    parts = unit.split("/")
    for n, part in enumerate(parts):
        sign = 1 if n == 0 else -1
        if n > 0 and part.startswith("(") and part.endswith(")"):
            part = part[1:-1]
        for token in part.split("."):
            if token == "1":
                continue
            m = re.fullmatch(r"([A-Za-z]+)(-?\d*)", token)
            if not m or m.group(1) not in _BASE:
                raise ValueError(f"unit {unit!r}: cannot interpret {token!r}")
            power = int(m.group(2) or 1) * sign
            for b, e in _BASE[m.group(1)].items():
                exps[b] = exps.get(b, 0) + e * power
    return {b: e for b, e in exps.items() if e}


# ----------------------------------------------------------------- sources
def source_hash() -> str:
    """Hash of PythonFMU's version, every package an FMU carries, the FMI library and this build script."""
    from pythonfmu import __version__

    h = hashlib.sha256()
    h.update(native.source_digest().encode())
    h.update(b"native" if native.library_bytes() is not None else b"stock")
    h.update(f"format {BUILD_FORMAT}".encode())
    h.update(__version__.encode())
    for d in PACKAGE_DIRS:
        for f in sorted(d.glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def fmu_stamp(path: Path) -> dict | None:
    try:
        with zipfile.ZipFile(path) as z:
            return json.loads(z.read(BUILD_STAMP))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def is_stale(path: Path, digest: str | None = None) -> bool:
    stamp = fmu_stamp(path)
    return stamp is None or stamp.get("source_hash") != (digest or source_hash())


# --------------------------------------------------------------- the build
def _block(spec: FmuSpec) -> Block:
    """The helper object of the wrapper class, instantiated in this process."""
    name = f"_cable_cosim_build_{spec.model_identifier}"
    mod_spec = importlib.util.spec_from_file_location(name, spec.script)
    assert mod_spec is not None and mod_spec.loader is not None, spec.script
    module = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(module)
    return getattr(module, spec.model_identifier)(instance_name="build").block


def _complete_model_description(xml_bytes: bytes, block: Block) -> bytes:
    root = ET.fromstring(xml_bytes)
    svs = root.findall("ModelVariables/ScalarVariable")
    index = {sv.attrib["name"]: i + 1 for i, sv in enumerate(svs)}
    # units
    units = sorted(set(block.units.values()))
    ud = ET.Element("UnitDefinitions")
    for u in units:
        ue = ET.SubElement(ud, "Unit", name=u)
        exps = base_unit(u)
        ET.SubElement(ue, "BaseUnit", {k: str(v) for k, v in exps.items()})
    children = list(root)
    pos = [i for i, c in enumerate(children) if c.tag == "CoSimulation"][0] + 1
    root.insert(pos, ud)
    for sv in svs:
        real = sv.find("Real")
        name = sv.attrib["name"]
        if real is not None and name in block.units:
            real.set("unit", block.units[name])
        if sv.get("causality") == "output":
            sv.set("initial", "calculated")
    # model structure
    for old in root.findall("ModelStructure"):
        root.remove(old)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    init = ET.SubElement(ms, "InitialUnknowns")
    params = [index[sv.attrib["name"]] for sv in svs if sv.get("causality") == "parameter"]
    for sv in svs:
        if sv.get("causality") != "output":
            continue
        name = sv.attrib["name"]
        deps = sorted(index[d] for d in block.dependencies[name])
        attrs = {"index": str(index[name]), "dependencies": " ".join(map(str, deps))}
        if deps:
            attrs["dependenciesKind"] = " ".join("dependent" for _ in deps)
        ET.SubElement(outs, "Unknown", attrs)
        ideps = sorted(set(deps) | set(params))
        ET.SubElement(init, "Unknown", {"index": str(index[name]), "dependencies": " ".join(map(str, ideps)),
                                        "dependenciesKind": " ".join("dependent" for _ in ideps)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_fmu(spec: FmuSpec, out_dir: Path, digest: str | None = None) -> Path:
    """Build one FMU into out_dir atomically; returns its path.

    The FMU's Linux binary is the project's FMI library (:mod:`master.native`) when a C
    compiler is available, else PythonFMU's stock library.
    """
    from pythonfmu.builder import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = digest or source_hash()
    block = _block(spec)
    with tempfile.TemporaryDirectory(prefix="cable_cosim_build_") as tmp:
        raw = FmuBuilder.build_FMU(
            spec.script, dest=Path(tmp) / spec.filename,
            project_files=[spec.script.parent, SUPPORT_DIR],
            needsExecutionTool=False,
            canHandleVariableCommunicationStepSize=spec.variable_step,
            canGetAndSetFMUstate=True, canSerializeFMUstate=True,
        )
        sys.modules.pop(spec.script.stem, None)
        final_tmp = Path(tmp) / "final.fmu"
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(final_tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            library = native.library_bytes()
            for item in zin.infolist():
                data = zin.read(item.filename)
                if library is not None and item.filename == native.linux_member(spec.model_identifier):
                    data = library
                if item.filename == "modelDescription.xml":
                    data = _complete_model_description(data, block)
                zout.writestr(item, data)
            zout.writestr(BUILD_STAMP, json.dumps({
                "model_identifier": spec.model_identifier, "source_hash": digest, "format": BUILD_FORMAT,
                "python": sys.version.split()[0],
            }, indent=1))
        dest = out_dir / spec.filename
        tmp_dest = out_dir / f".{spec.filename}.tmp{os.getpid()}"
        shutil.copyfile(final_tmp, tmp_dest)
        os.replace(tmp_dest, dest)
    return dest


def build_all(out_dir: Path | str = "fmus", force: bool = False, names=None, log=print) -> dict[str, Path]:
    """Build every FMU (or ``names``) that is missing or stale; returns name -> path."""
    out_dir = Path(out_dir)
    digest = source_hash()
    result = {}
    for name, spec in FMUS.items():
        if names is not None and name not in names:
            continue
        path = out_dir / spec.filename
        if force or not path.exists() or is_stale(path, digest):
            build_fmu(spec, out_dir, digest)
            if log:
                log(f"built {path}")
        result[name] = path
    return result
