"""Build the project's FMUs with PythonFMU (FMI 2.0) or PythonFMU3 (FMI 3.0) (:func:`build_all`).

PythonFMU or PythonFMU3 builds each FMU from its wrapper script for that FMI version
(:mod:`master.builder.layout`: ``*_fmu.py``, ``*_fmu3.py``, one of each over the same block); the build then
replaces its Linux binary by the project's FMI library (:mod:`master.builder.native`), completes
its modelDescription.xml (:mod:`master.builder.model_description`), adds the bytecode of its
Python files and a build stamp (:mod:`master.builder.stamp`):

- the bytecode of every Python file under ``resources/`` for the building Python, as
  hash-checked ``.pyc`` files (PEP 552, :func:`bytecode`): the FMU's modules then load
  without being compiled, also on a host that writes no bytecode; another Python, or a
  source that differs, compiles the sources as always;
- ``resources/cable_cosim_fmu.txt``, the final modelDescription's GUID (FMI 3.0: instantiation
  token) and capabilities for the project's FMI library (:func:`master.builder.native.resource_member`);
- the build stamp ``resources/cable_cosim_build.json``: the hash of the sources (stale
  FMUs are rebuilt) and the hash of the archive's own files (a corrupt FMU is rebuilt).

Each FMU is self-contained: it carries a copy of its wrapper's package and of the packages
those import (:func:`master.builder.layout.carried`) under ``resources/``, renamed to a
private, versioned name of its own (:func:`private_name`, e.g.
``cable_cosim_1a2b3c4d5e6f_CablePlant_plant_fmu``), with the imports of the copies and of
the wrapper script rewritten to match. Whatever the host has imported, the FMU runs the
code it carries, tracebacks point into its resources, and FMUs built from different
sources run side by side in one process. The build instantiates the bundled wrapper class
in this process to read its units, dependencies and start values.
"""
from __future__ import annotations

import ast
import importlib.util
import json
import os
import re
import shutil
import sys
import tempfile
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError
from . import kernels, model_description, native
from .layout import FMI_VERSIONS, KERNELS, FmuSpec, carried, fmu_specs, packages, without_wrapper
from .stamp import BUILD_FORMAT, BUILD_STAMP, content_hash, is_stale, source_hash, verify_fmu

if TYPE_CHECKING:
    from pythonfmu import Fmi2Slave
    from pythonfmu3 import Fmi3Slave


def private_name(name: str, digest: str, model_identifier: str) -> str:
    """The private, versioned name under which one FMU carries a project package or its script."""
    return f"cable_cosim_{digest[:12]}_{model_identifier}_{name}"


def rewrite_imports(source: str, digest: str, model_identifier: str, carried: Iterable[str]) -> str:
    """``source`` with its absolute imports of the ``carried`` packages renamed to their private names.

    Only ``from PACKAGE[.module] import ...`` is rewritten; ``import PACKAGE`` is refused.
    """
    carried = set(carried)
    lines = source.splitlines(keepends=True)
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] in carried for a in node.names):
            raise ValueError(f"line {node.lineno}: write 'from PACKAGE import NAME' for a project package")
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] in carried:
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
    folders = packages()
    names = carried(spec)
    bundled = []
    for name in names:
        dest = folder / "packages" / private_name(name, digest, spec.model_identifier)
        dest.mkdir(parents=True)
        for f in sorted(folders[name].glob("*.py")):
            text = rewrite_imports(f.read_text(), digest, spec.model_identifier, names)
            if f.name == KERNELS and text != f.read_text():
                raise ValueError(f"{f}: a kernels module imports nothing from the project (its source is hashed)")
            (dest / f.name).write_text(text)
        source = folders[name] / KERNELS
        compiled = kernels.extension(source) if source.is_file() else None
        if compiled is not None:
            (dest / compiled[0]).write_bytes(compiled[1])
        bundled.append(dest)
    script = folder / "script" / f"{private_name(spec.script.stem, digest, spec.model_identifier)}.py"
    script.parent.mkdir()
    script.write_text(rewrite_imports(spec.script.read_text(), digest, spec.model_identifier, names))
    return script, bundled


def _forget(spec: FmuSpec, digest: str, paths: list[str]) -> None:
    """Drop the bundle's modules from sys.modules and its folders from sys.path."""
    prefix = private_name("", digest, spec.model_identifier)
    for name in [m for m in sys.modules if m.startswith(prefix)]:
        del sys.modules[name]
    sys.path[:] = [p for p in sys.path if p not in paths]


def _slave(spec: FmuSpec, script: Path) -> Fmi2Slave | Fmi3Slave:
    """The bundled wrapper class, instantiated in this process (its packages must be importable)."""
    mod_spec = importlib.util.spec_from_file_location(script.stem, script)
    assert mod_spec is not None and mod_spec.loader is not None, script
    module = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(module)
    return getattr(module, spec.model_identifier)(instance_name="build")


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


def _build_raw(spec: FmuSpec, script: Path, dest: Path, packages: list[Path]) -> Path:
    """The FMU as PythonFMU (FMI 2.0) or PythonFMU3 (FMI 3.0) builds it from the bundled script."""
    if spec.fmi_version == 2:
        from pythonfmu.builder import FmuBuilder

        return Path(FmuBuilder.build_FMU(script, dest=dest, project_files=packages, needsExecutionTool=False,
                                         canHandleVariableCommunicationStepSize=spec.variable_step))
    from pythonfmu3.builder import FmuBuilder as Fmu3Builder

    # the capability flags as options: PythonFMU3 0.3.4 writes canHandleVariableCommunicationStepSize from another one
    return Path(Fmu3Builder.build_FMU(script, dest=dest, project_files=packages, needsExecutionTool=False,
                                      canHandleVariableCommunicationStepSize=spec.variable_step,
                                      canGetAndSetFMUState=True, canSerializeFMUState=True))


def build_fmu(spec: FmuSpec, out_dir: Path, digest: str | None = None) -> Path:
    """Build one FMU into out_dir atomically; returns its path.

    The FMU's Linux binary is the project's FMI library (:mod:`master.builder.native`) when a C
    compiler is available, else PythonFMU's (PythonFMU3's) stock library.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = digest or source_hash(spec)
    with tempfile.TemporaryDirectory(prefix="cable_cosim_build_") as tmp:
        script, packages = _bundle(spec, digest, Path(tmp))
        paths = [str(packages[0].parent), str(script.parent)]
        _forget(spec, digest, paths)
        sys.path.insert(0, paths[0])
        try:
            slave = _slave(spec, script)
            raw = _build_raw(spec, script, Path(tmp) / spec.filename, packages)
            final_tmp = Path(tmp) / "final.fmu"
            library = native.library_bytes()
            complete = model_description.complete if spec.fmi_version == 2 else model_description.complete3
            with zipfile.ZipFile(raw) as zin:
                # PythonFMU3 adds the C++ sources of its own binary: not those of the FMU's
                members = [(item, zin.read(item.filename)) for item in zin.infolist()
                           if not item.filename.startswith("sources/")]
            for i, (item, data) in enumerate(members):
                if library is not None and item.filename == native.linux_member(spec.model_identifier,
                                                                                 spec.fmi_version):
                    members[i] = item, library
                if item.filename == "modelDescription.xml":
                    members[i] = item, complete(data, slave)
            final_md = next(data for item, data in members if item.filename == "modelDescription.xml")
            members.append(native.resource_member(final_md))  # its GUID and capabilities, for the FMI library
            members += bytecode(members, Path(tmp) / "bytecode")
            stamp = {"model_identifier": spec.model_identifier, "source_hash": digest, "format": BUILD_FORMAT,
                     "fmi_version": f"{spec.fmi_version}.0", "python": sys.version.split()[0],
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


def build_all(out_dir: Path | str = "fmus", force: bool = False, names: Iterable[str] | None = None,
              log: Callable[[str], None] | None = print, progress: bool | None = None,
              fmi_version: int = 2) -> dict[str, Path]:
    """Build every FMU of FMI ``fmi_version`` (2 or 3; or those of ``names``) that is missing, stale or corrupt
    into ``out_dir``; return name -> path.

    Each FMU is checked once (its build stamp and :func:`verify_fmu`). Before building, ``log`` gets one line
    naming the FMUs to build and about how long it takes, and one line per controller that has no wrapper for
    that version; ``progress`` shows a bar over them on stderr (None: when stderr is a terminal).
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    if fmi_version not in FMI_VERSIONS:
        raise ConfigError(f"fmi_version = {fmi_version!r} is not allowed: choose one of "
                          + ", ".join(map(str, FMI_VERSIONS)))
    specs = fmu_specs(fmi_version)
    if names is None and log:
        for name in without_wrapper(fmi_version):
            log(f"controller {name} has no FMI {fmi_version}.0 wrapper: its FMU is not built for FMI {fmi_version}.0")
    wanted = list(specs) if names is None else list(names)
    for name in wanted:
        if name not in specs:
            raise ConfigError(f"FMU {name!r} is not allowed: choose from {', '.join(specs)}")
    todo: list[tuple[FmuSpec, str, str | None]] = []
    for name in wanted:
        spec = specs[name]
        path = out_dir / spec.filename
        digest = source_hash(spec)
        fresh = not force and path.exists() and not is_stale(path, digest)
        problem = verify_fmu(path) if fresh else None
        if not fresh or problem:
            todo.append((spec, digest, problem))
    if todo and log:
        log(f"building {len(todo)} FMU{'s' if len(todo) > 1 else ''} into {out_dir}/ (once, {build_estimate(todo)})")
    show = sys.stderr.isatty() if progress is None else progress
    with tqdm(todo, disable=not show or len(todo) < 2, unit="FMU", file=sys.stderr, leave=False) as bar:
        for spec, digest, problem in bar:
            bar.set_postfix_str(spec.model_identifier, refresh=True)
            build_fmu(spec, out_dir, digest)
            if log:
                log(f"rebuilt {problem}" if problem else f"built {out_dir / spec.filename}")
    return {name: out_dir / specs[name].filename for name in wanted}


def build_estimate(todo: list[tuple[FmuSpec, str, str | None]]) -> str:
    """About how long building ``todo`` takes: a few seconds an FMU, and about 10 s for each package whose
    kernels numba compiles for the first time."""
    folders = packages()
    first = {name for spec, _, _ in todo for name in carried(spec)
             if (folders[name] / KERNELS).is_file() and not kernels.is_cached(folders[name] / KERNELS)}
    return f"about {3 * len(todo) + 10 * len(first)} s"
