"""The project's own FMI 2.0 export library for PythonFMU slaves: compile it, find it, put it into an FMU.

``fmu_support/native/cable_cosim_fmi2.c`` replaces PythonFMU 0.7.0's
``libpythonfmu-export.so`` as the Linux binary of our FMUs (the README next to
it says why and how it behaves). This module compiles it with the machine's C
compiler against this interpreter's headers and fmpy's copy of the FMI 2.0
headers, once per (source, Python, compiler): the result is cached in the
``native`` cache (:mod:`master.cache`), written under a temporary name and
renamed into place, so concurrent builds are safe.

For the build (:mod:`master.build.fmus`): an FMU's Linux binary is the archive member
:func:`linux_member` ``(model_identifier)``; :func:`library_bytes` gives the bytes
to store there, or None when no compiler or no Python headers are available
(then the stock binary stays, and one warning line is printed);
:func:`source_digest` identifies the library for the build stamp.
:func:`install_library` rewrites an already built FMU.
"""
from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmu_support

from ..cache import cache_dir

SOURCE = Path(fmu_support.__file__).resolve().parent / "native" / "cable_cosim_fmi2.c"
FLAGS = ["-shared", "-fPIC", "-O2", "-std=c11", "-Wall", "-Wextra", "-Werror", "-fvisibility=hidden"]
NO_COMPILER = ("cable-cosim: no C compiler found; the FMUs use PythonFMU's stock library, which may abort some "
               "native hosts at exit (see fmu_support/native/README.md)")

_warned: set[str] = set()


def warn_once(text: str) -> None:
    """Print ``text`` on stderr, once per process."""
    if text not in _warned:
        _warned.add(text)
        print(text, file=sys.stderr)


def compiler() -> str | None:
    """The C compiler: ``$CC`` if set and found, else gcc, else cc."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name:
            found = shutil.which(name)
            if found:
                return found
    return None


def python_include() -> Path | None:
    """This interpreter's C headers (the folder with Python.h), or None."""
    inc = Path(sysconfig.get_paths()["include"])
    return inc if (inc / "Python.h").is_file() else None


def fmi_include() -> Path | None:
    """fmpy's copy of the FMI 2.0 standard headers (fmi2Functions.h), or None."""
    try:
        import fmpy
    except ImportError:  # pragma: no cover - fmpy is a dependency
        return None
    inc = Path(fmpy.__file__).resolve().parent / "c-code"
    return inc if (inc / "fmi2Functions.h").is_file() else None


def source_digest() -> str:
    """sha256 of the library's C source (for build stamps); "missing" if the source is not installed."""
    return hashlib.sha256(SOURCE.read_bytes()).hexdigest() if SOURCE.is_file() else "missing"


def _compiler_version(cc: str) -> str:
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        return proc.stdout.splitlines()[0] if proc.stdout else cc
    except (OSError, subprocess.SubprocessError):
        return cc


def _key(cc: str, py_inc: Path, fmi_inc: Path) -> str:
    h = hashlib.sha256()
    h.update(SOURCE.read_bytes())
    h.update((fmi_inc / "fmi2Functions.h").read_bytes())
    for part in (sys.version, str(py_inc), _compiler_version(cc), " ".join(FLAGS)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


@functools.cache
def _compiled(cache: Path) -> Path | None:
    if not SOURCE.is_file():
        warn_once(f"cable-cosim: {SOURCE} is not installed; the FMUs use PythonFMU's stock library, which may abort "
              "some native hosts at exit (see fmu_support/native/README.md)")
        return None
    cc, py_inc, fmi_inc = compiler(), python_include(), fmi_include()
    if cc is None or py_inc is None or fmi_inc is None:
        warn_once(NO_COMPILER if cc is None else NO_COMPILER.replace(
            "no C compiler found", "no Python C headers found" if py_inc is None else "no FMI 2.0 headers found"))
        return None
    target = cache / f"cable_cosim_fmi2-{_key(cc, py_inc, fmi_inc)}.so"
    if target.is_file():
        return target
    cache.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".cable_cosim_fmi2-", suffix=".so", dir=cache)
    os.close(fd)
    cmd = [cc, *FLAGS, f"-I{py_inc}", f"-I{fmi_inc}", str(SOURCE), "-o", tmp]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            first = next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr.strip()[:200])
            warn_once(f"cable-cosim: compiling {SOURCE.name} failed ({first}); the FMUs use PythonFMU's stock library")
            return None
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def export_library(cache: Path | str | None = None) -> Path | None:
    """Path of the compiled library (compiled on first use), or None with one warning line on stderr."""
    return _compiled(Path(cache) if cache is not None else cache_dir("native"))


def library_bytes(cache: Path | str | None = None) -> bytes | None:
    """The compiled library's bytes, for an FMU's :func:`linux_member`; None when it cannot be compiled."""
    path = export_library(cache)
    return path.read_bytes() if path is not None else None


def linux_member(model_identifier: str) -> str:
    """The archive member of an FMU's Linux binary."""
    return f"binaries/linux64/{model_identifier}.so"


def model_identifier(fmu: Path | str) -> str:
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None or not cs.get("modelIdentifier"):
        raise ValueError(f"{fmu}: no co-simulation modelIdentifier in modelDescription.xml")
    return str(cs.get("modelIdentifier"))


def install_library(fmu: Path | str, library: bytes | None = None) -> bool:
    """Replace the Linux binary of a built FMU by our library (atomically); False if it cannot be compiled."""
    data = library if library is not None else library_bytes()
    if data is None:
        return False
    fmu = Path(fmu)
    member = linux_member(model_identifier(fmu))
    fd, tmp = tempfile.mkstemp(prefix=f".{fmu.name}.", dir=fmu.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            found = False
            for item in zin.infolist():
                if item.filename == member:
                    found = True
                    zout.writestr(item, data)
                else:
                    zout.writestr(item, zin.read(item.filename))
            if not found:
                info = zipfile.ZipInfo(member)
                info.external_attr = 0o755 << 16
                info.compress_type = zipfile.ZIP_DEFLATED
                zout.writestr(info, data)
        os.replace(tmp, fmu)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return True
