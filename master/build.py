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
- start values written with ``repr`` (they round-trip to the float64 defaults);
- ``DefaultExperiment`` (0 to 20 s, step 1 ms: ``cable-cosim run``'s defaults) and
  ``canGetAndSetFMUstate``/``canSerializeFMUstate``;
- the bytecode of every Python file under ``resources/`` for the building Python, as
  hash-checked ``.pyc`` files (PEP 552, :func:`bytecode`): the FMU's modules then load
  without being compiled, also on a host that writes no bytecode; another Python, or a
  source that differs, compiles the sources as always;
- ``resources/cable_cosim_fmu.txt``, the final modelDescription's GUID and FMU state
  capabilities for the project's FMI library (:func:`master.native.resource_member`);
- a build stamp in ``resources/cable_cosim_build.json``: the hash of the sources (stale
  FMUs are rebuilt) and the hash of the archive's own files (a corrupt FMU is rebuilt,
  :func:`verify_fmu`).

Each FMU is self-contained: it carries a copy of its own package and of
``fmu_support`` under ``resources/``, renamed to a private, versioned name of its
own (:func:`private_name`, e.g. ``cable_cosim_1a2b3c4d5e6f_CablePlant_plant_fmu``),
with the imports of the copies and of the wrapper script rewritten to match.
Whatever the host has imported, the FMU runs the code it carries, tracebacks point
into its resources, and FMUs built from different sources run side by side in one
process.

Units and dependencies are those the wrapper's helper object records
(``slave.block.units``, ``slave.block.dependencies``, see :mod:`fmu_support.slave`):
the build instantiates the bundled wrapper class in this process to read them and the
start values.
"""
from __future__ import annotations

import ast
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
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

import controller_fmu
import fmu_support
import plant_fmu
import signal_fmu
from master import kernels, native

if TYPE_CHECKING:
    from pythonfmu import Fmi2Slave

PLANT_DIR = Path(plant_fmu.__file__).resolve().parent
CONTROLLER_DIR = Path(controller_fmu.__file__).resolve().parent
SIGNAL_DIR = Path(signal_fmu.__file__).resolve().parent
SUPPORT_DIR = Path(fmu_support.__file__).resolve().parent
PACKAGES = {"plant_fmu": PLANT_DIR, "controller_fmu": CONTROLLER_DIR, "signal_fmu": SIGNAL_DIR,
            "fmu_support": SUPPORT_DIR}
PACKAGE_DIRS = tuple(PACKAGES.values())
BUILD_STAMP = "resources/cable_cosim_build.json"
#: a package's fast form; the FMU also carries its compiled extension when numba can build it (master.kernels)
KERNELS = "kernels.py"
BUILD_FORMAT = 3
#: every modelDescription's DefaultExperiment: cable-cosim run's defaults
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.001"}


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
    from importlib.metadata import version

    h = hashlib.sha256()
    h.update(native.source_digest().encode())
    h.update(b"native" if native.library_bytes() is not None else b"stock")
    h.update(f"format {BUILD_FORMAT}".encode())
    h.update(version("pythonfmu").encode())
    for d in PACKAGE_DIRS:
        for f in sorted(d.glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
        if (d / KERNELS).is_file():
            h.update(kernels.digest(d / KERNELS).encode())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def _hashed(name: str) -> bool:
    return (name == "modelDescription.xml" or name.startswith("resources/")) and name != BUILD_STAMP \
        and not name.endswith("/")


def content_hash(files: dict[str, bytes]) -> str:
    """Hash of an FMU's modelDescription.xml and every file under resources/ but the build stamp."""
    h = hashlib.sha256()
    for name in sorted(n for n in files if _hashed(n)):
        h.update(name.encode() + b"\0")
        h.update(files[name])
    return h.hexdigest()


def verify_fmu(path: Path | str) -> str | None:
    """One line naming what is wrong with a built FMU, or None when it is sound.

    Checks the zip archive, the CRC of every member, the build stamp and the hash of the
    bundled files it records, and that modelDescription.xml parses.
    """
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
            if bad is not None:
                return f"{path}: member {bad} is corrupt (CRC check failed)"
            try:
                stamp = json.loads(z.read(BUILD_STAMP))
            except (KeyError, ValueError):
                return f"{path}: no readable build stamp {BUILD_STAMP}"
            if stamp.get("content_hash") != content_hash({n: z.read(n) for n in z.namelist() if _hashed(n)}):
                return f"{path}: the bundled files differ from those recorded in its build stamp"
            ET.fromstring(z.read("modelDescription.xml"))
    except FileNotFoundError:
        return f"{path}: no such file"
    except ET.ParseError as exc:
        return f"{path}: modelDescription.xml is not well-formed XML ({exc})"
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        return f"{path}: not a readable FMU archive ({exc})"
    return None


def fmu_stamp(path: Path) -> dict | None:
    try:
        with zipfile.ZipFile(path) as z:
            return json.loads(z.read(BUILD_STAMP))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def is_stale(path: Path, digest: str | None = None) -> bool:
    stamp = fmu_stamp(path)
    return stamp is None or stamp.get("source_hash") != (digest or source_hash())


# -------------------------------------------------------------- bundling
def private_name(name: str, digest: str, model_identifier: str) -> str:
    """The private, versioned name under which one FMU carries a project package or its script."""
    return f"cable_cosim_{digest[:12]}_{model_identifier}_{name}"


def rewrite_imports(source: str, digest: str, model_identifier: str) -> str:
    """``source`` with its absolute imports of the project's packages renamed to their private names.

    Only ``from PACKAGE[.module] import ...`` is rewritten; ``import PACKAGE`` is refused.
    """
    lines = source.splitlines(keepends=True)
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] in PACKAGES for a in node.names):
            raise ValueError(f"line {node.lineno}: write 'from PACKAGE import NAME' for a project package")
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] in PACKAGES:
            top = node.module.split(".")[0]
            i = node.lineno - 1
            private = private_name(top, digest, model_identifier)
            line, n = re.subn(rf"\bfrom(\s+){top}\b", rf"from\g<1>{private}", lines[i], count=1)
            if n != 1:
                raise ValueError(f"line {node.lineno}: cannot rewrite the import of {node.module}")
            lines[i] = line
    return "".join(lines)


def _bundle(spec: FmuSpec, digest: str, folder: Path) -> tuple[Path, list[Path]]:
    """Rewritten copies of the wrapper script and of the packages it carries, under ``folder``.

    Returns (script, package folders) for PythonFMU's builder.
    """
    packages = []
    for name in (spec.script.parent.name, "fmu_support"):
        dest = folder / "packages" / private_name(name, digest, spec.model_identifier)
        dest.mkdir(parents=True)
        for f in sorted(PACKAGES[name].glob("*.py")):
            text = rewrite_imports(f.read_text(), digest, spec.model_identifier)
            if f.name == KERNELS and text != f.read_text():
                raise ValueError(f"{f}: a kernels module imports nothing from the project (its source is hashed)")
            (dest / f.name).write_text(text)
        compiled = kernels.extension(PACKAGES[name] / KERNELS) if (PACKAGES[name] / KERNELS).is_file() else None
        if compiled is not None:
            (dest / compiled[0]).write_bytes(compiled[1])
        packages.append(dest)
    script = folder / "script" / f"{private_name(spec.script.stem, digest, spec.model_identifier)}.py"
    script.parent.mkdir()
    script.write_text(rewrite_imports(spec.script.read_text(), digest, spec.model_identifier))
    return script, packages


def _forget(spec: FmuSpec, digest: str, paths: list[str]) -> None:
    """Drop the bundle's modules from sys.modules and its folders from sys.path."""
    prefix = private_name("", digest, spec.model_identifier)
    for name in [m for m in sys.modules if m.startswith(prefix)]:
        del sys.modules[name]
    sys.path[:] = [p for p in sys.path if p not in paths]


def _slave(spec: FmuSpec, script: Path) -> Fmi2Slave:
    """The bundled wrapper class, instantiated in this process (its packages must be importable)."""
    mod_spec = importlib.util.spec_from_file_location(script.stem, script)
    assert mod_spec is not None and mod_spec.loader is not None, script
    module = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(module)
    return getattr(module, spec.model_identifier)(instance_name="build")


def _complete_model_description(xml_bytes: bytes, slave: Fmi2Slave) -> bytes:
    block = slave.block
    root = ET.fromstring(xml_bytes)
    svs = root.findall("ModelVariables/ScalarVariable")
    index = {sv.attrib["name"]: i + 1 for i, sv in enumerate(svs)}
    # capabilities and the default experiment
    cs = root.find("CoSimulation")
    assert cs is not None
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    for old in root.findall("DefaultExperiment"):
        root.remove(old)
    names = [c.tag for c in root]
    root.insert(names.index("ModelVariables"), ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))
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
        if real is not None and "start" in real.attrib:
            real.set("start", repr(float(slave.get_real([int(sv.attrib["valueReference"])])[0])))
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


def bytecode(members: list[tuple[zipfile.ZipInfo, bytes]], tmp: Path) -> list[tuple[zipfile.ZipInfo, bytes]]:
    """Zip members ``resources/.../__pycache__/NAME.<cache tag>.pyc``: the hash-checked bytecode of every
    Python file under ``resources/`` in ``members``, compiled by this Python (``tmp``: a scratch folder)."""
    import py_compile

    out: list[tuple[zipfile.ZipInfo, bytes]] = []
    if sys.implementation.cache_tag is None:  # a Python that reads and writes no bytecode
        return out
    for item, data in members:
        name = item.filename
        if not (name.startswith("resources/") and name.endswith(".py")):
            continue
        source = tmp / name
        source.parent.mkdir(parents=True, exist_ok=True)
        source.write_bytes(data)
        folder, _, file = name.rpartition("/")
        member = f"{folder}/__pycache__/{file[:-3]}.{sys.implementation.cache_tag}.pyc"
        compiled = tmp / member
        py_compile.compile(str(source), cfile=str(compiled), dfile=name, doraise=True,
                           invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
        info = zipfile.ZipInfo(member, date_time=item.date_time)
        info.compress_type = zipfile.ZIP_DEFLATED
        out.append((info, compiled.read_bytes()))
    return out


def build_fmu(spec: FmuSpec, out_dir: Path, digest: str | None = None) -> Path:
    """Build one FMU into out_dir atomically; returns its path.

    The FMU's Linux binary is the project's FMI library (:mod:`master.native`) when a C
    compiler is available, else PythonFMU's stock library.
    """
    from pythonfmu.builder import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = digest or source_hash()
    with tempfile.TemporaryDirectory(prefix="cable_cosim_build_") as tmp:
        script, packages = _bundle(spec, digest, Path(tmp))
        paths = [str(packages[0].parent), str(script.parent)]
        _forget(spec, digest, paths)
        sys.path.insert(0, paths[0])
        try:
            slave = _slave(spec, script)
            raw = FmuBuilder.build_FMU(
                script, dest=Path(tmp) / spec.filename, project_files=packages,
                needsExecutionTool=False,
                canHandleVariableCommunicationStepSize=spec.variable_step,
            )
            final_tmp = Path(tmp) / "final.fmu"
            library = native.library_bytes()
            with zipfile.ZipFile(raw) as zin:
                members = [(item, zin.read(item.filename)) for item in zin.infolist()]
            for i, (item, data) in enumerate(members):
                if library is not None and item.filename == native.linux_member(spec.model_identifier):
                    members[i] = item, library
                if item.filename == "modelDescription.xml":
                    members[i] = item, _complete_model_description(data, slave)
            final_md = next(data for item, data in members if item.filename == "modelDescription.xml")
            members.append(native.resource_member(final_md))  # its GUID and capabilities, for the FMI library
            members += bytecode(members, Path(tmp) / "bytecode")
            stamp = {"model_identifier": spec.model_identifier, "source_hash": digest, "format": BUILD_FORMAT,
                     "python": sys.version.split()[0],
                     "content_hash": content_hash({item.filename: data for item, data in members})}
            with zipfile.ZipFile(final_tmp, "w", zipfile.ZIP_DEFLATED) as zout:
                for item, data in members:
                    zout.writestr(item, data)
                zout.writestr(BUILD_STAMP, json.dumps(stamp, indent=1))
        finally:
            _forget(spec, digest, paths)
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
        fresh = not force and path.exists() and not is_stale(path, digest)
        problem = verify_fmu(path) if fresh else None
        if not fresh or problem:
            build_fmu(spec, out_dir, digest)
            if log:
                log(f"rebuilt {problem}" if problem else f"built {path}")
        result[name] = path
    return result
