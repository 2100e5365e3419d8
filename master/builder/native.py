"""The project's own FMI export library for PythonFMU and PythonFMU3 slaves: compile it, find it, put it into an FMU.

The C sources in ``fmu_support/native/`` replace PythonFMU 0.7.0's and PythonFMU3
0.3.4's ``libpythonfmu-export.so`` as the Linux binary of our FMUs (the README next to
them says why and how it behaves). This module compiles them into one shared
library, with an FMI 2.0 and an FMI 3.0 ABI layer over one Python bridge, with the
machine's C compiler against this interpreter's headers and fmpy's copy of the
FMI 2.0 and 3.0 headers, once per (sources, Python, compiler), with
:data:`FLAGS` (no ``-Werror``: a compiler's new warning must not cost the FMUs
their library; the test suite compiles with :data:`STRICT_FLAGS` as well and
fails on any warning). The result is cached in the ``native`` cache
(:mod:`master.cache`), written under a temporary name and renamed into place,
so concurrent builds are safe.

One library serves both versions: the FMI 2.0 and FMI 3.0 function names do not clash,
each FMU's modelDescription.xml tells the importer which of them to call, and the shared
bridge, resource reader and log queue are compiled and cached once. Each layer reads the
resource file of its own version, so an FMI 2.0 FMU's binary called through FMI 3.0 (or the
reverse) refuses to instantiate with a message.

For the build (:mod:`master.builder.fmus`): an FMU's Linux binary is the archive member
:func:`linux_member` ``(model_identifier, fmi_version)``; :func:`library_bytes` gives the bytes
to store there, or None when no compiler or no Python headers are available
(then the stock binary stays, and one warning line is printed);
:func:`source_digest` identifies the library for the build stamp;
:func:`resource_member` is the resource file the library reads at
instantiation (:data:`RESOURCE`: the GUID and capabilities of the final
modelDescription.xml). :func:`install_library` rewrites an already built FMU.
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

SOURCE_DIR = Path(fmu_support.__file__).resolve().parent / "native"
#: how cable-cosim build compiles the library
FLAGS = ["-shared", "-fPIC", "-O2", "-std=c11", "-fvisibility=hidden"]
#: added by the developers' check (tests/integration/test_native_export.py): any warning fails it
STRICT_FLAGS = ["-Wall", "-Wextra", "-Wmissing-prototypes", "-Werror"]
#: the FMU member the library reads at fmi2Instantiate (fmu_support/native/fmu_resources.h)
RESOURCE = "resources/cable_cosim_fmu.txt"
NO_COMPILER = ("cable-cosim: no C compiler found; the FMUs use PythonFMU's and PythonFMU3's stock libraries, which "
               "may crash or abort native hosts (see fmu_support/native/README.md)")
#: the FMI headers the library is compiled against (fmpy's copy of the standard's)
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h", "fmi3Functions.h",
               "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")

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
    """fmpy's copy of the FMI 2.0 and 3.0 standard headers (:data:`FMI_HEADERS`), or None."""
    try:
        import fmpy
    except ImportError:  # pragma: no cover - fmpy is a dependency
        return None
    inc = Path(fmpy.__file__).resolve().parent / "c-code"
    return inc if all((inc / h).is_file() for h in FMI_HEADERS) else None


def sources() -> list[Path]:
    """The library's C files and headers (``fmu_support/native/*.c``, ``*.h``), by name."""
    return sorted([*SOURCE_DIR.glob("*.c"), *SOURCE_DIR.glob("*.h")])


def source_digest() -> str:
    """sha256 of the library's sources (for build stamps); "missing" if they are not installed."""
    files = sources()
    if not any(f.suffix == ".c" for f in files):
        return "missing"
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def compile_command(cc: str, py_inc: Path, fmi_inc: Path, output: Path | str, strict: bool = False) -> list[str]:
    """The command that compiles the library into ``output`` (with :data:`STRICT_FLAGS` when ``strict``)."""
    return [cc, *FLAGS, *(STRICT_FLAGS if strict else []), f"-I{py_inc}", f"-I{fmi_inc}",
            *[str(f) for f in sources() if f.suffix == ".c"], "-o", str(output)]


def _compiler_version(cc: str) -> str:
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        return proc.stdout.splitlines()[0] if proc.stdout else cc
    except (OSError, subprocess.SubprocessError):
        return cc


def _key(cc: str, py_inc: Path, fmi_inc: Path) -> str:
    h = hashlib.sha256()
    h.update(source_digest().encode())
    for header in FMI_HEADERS:
        h.update((fmi_inc / header).read_bytes())
    for part in (sys.version, str(py_inc), _compiler_version(cc), " ".join(FLAGS)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


@functools.cache
def _compiled(cache: Path) -> Path | None:
    if source_digest() == "missing":
        warn_once(f"cable-cosim: the C sources in {SOURCE_DIR} are not installed; the FMUs use PythonFMU's stock "
                  "library, which may abort some native hosts at exit (see fmu_support/native/README.md)")
        return None
    cc, py_inc, fmi_inc = compiler(), python_include(), fmi_include()
    if cc is None or py_inc is None or fmi_inc is None:
        warn_once(NO_COMPILER if cc is None else NO_COMPILER.replace(
            "no C compiler found",
            "no Python C headers found" if py_inc is None else "no FMI 2.0 and 3.0 headers found"))
        return None
    target = cache / f"cable_cosim_fmi-{_key(cc, py_inc, fmi_inc)}.so"
    if target.is_file():
        return target
    cache.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".cable_cosim_fmi-", suffix=".so", dir=cache)
    os.close(fd)
    cmd = compile_command(cc, py_inc, fmi_inc, tmp)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            first = next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr.strip()[:200])
            warn_once(f"cable-cosim: compiling {SOURCE_DIR} failed ({first}); the FMUs use their tool's stock library")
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


def linux_member(model_identifier: str, fmi_version: int = 2) -> str:
    """The archive member of an FMU's Linux binary (FMI 2.0: ``linux64``, FMI 3.0: ``x86_64-linux``)."""
    platform = "linux64" if fmi_version == 2 else "x86_64-linux"
    return f"binaries/{platform}/{model_identifier}.so"


def model_identifier(fmu: Path | str) -> str:
    return _identity(fmu)[0]


def _identity(fmu: Path | str) -> tuple[str, int]:
    """(modelIdentifier, FMI major version) of a built FMU."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None or not cs.get("modelIdentifier"):
        raise ValueError(f"{fmu}: no co-simulation modelIdentifier in modelDescription.xml")
    return str(cs.get("modelIdentifier")), fmi_major(root)


def fmi_major(root: ET.Element) -> int:
    """2 or 3: the FMI version of a modelDescription.xml's root element."""
    version = root.get("fmiVersion", "")
    if version.startswith("2."):
        return 2
    if version.startswith("3."):
        return 3
    raise ValueError(f"modelDescription.xml: fmiVersion={version!r}, expected 2.0 or 3.0")


#: the resource file's keys per FMI version: (token, capabilities), named as in modelDescription.xml
RESOURCE_KEYS = {2: ("guid", ("canGetAndSetFMUstate", "canSerializeFMUstate")),
                 3: ("instantiationToken", ("canGetAndSetFMUState", "canSerializeFMUState", "hasEventMode"))}


def fmu_resource(xml_bytes: bytes) -> bytes:
    """The text of :data:`RESOURCE` for an FMU with this modelDescription.xml.

    ``key=value`` lines: the token (FMI 2.0 ``guid``, FMI 3.0 ``instantiationToken``),
    ``modelIdentifier`` and the capabilities (FMI 2.0 ``canGetAndSetFMUstate`` and
    ``canSerializeFMUstate``; FMI 3.0 ``canGetAndSetFMUState``, ``canSerializeFMUState`` and
    ``hasEventMode``; ``true`` or ``false``, absent means false), the values the library
    checks and obeys at run time.
    """
    root = ET.fromstring(xml_bytes)
    cs = root.find("CoSimulation")
    if cs is None:
        raise ValueError("modelDescription.xml has no CoSimulation element")
    token, flags = RESOURCE_KEYS[fmi_major(root)]
    values = {token: root.get(token), "modelIdentifier": cs.get("modelIdentifier")}
    for key in flags:
        flag = cs.get(key, "false").strip()
        if flag not in ("true", "false", "1", "0"):
            raise ValueError(f"modelDescription.xml: {key}={flag!r}, expected true or false")
        values[key] = "true" if flag in ("true", "1") else "false"
    lines = ["# the values of modelDescription.xml that the FMU's binary needs (fmu_support/native/README.md)"]
    for key, value in values.items():
        if not value or "\n" in value or "\r" in value:
            raise ValueError(f"modelDescription.xml: {key}={value!r} cannot be written as one key=value line")
        lines.append(f"{key}={value}")
    return ("\n".join(lines) + "\n").encode()


def resource_member(xml_bytes: bytes) -> tuple[zipfile.ZipInfo, bytes]:
    """The FMU member :data:`RESOURCE` for an FMU with this modelDescription.xml (:func:`fmu_resource`)."""
    info = zipfile.ZipInfo(RESOURCE)
    info.compress_type = zipfile.ZIP_DEFLATED
    return info, fmu_resource(xml_bytes)


def install_library(fmu: Path | str, library: bytes | None = None) -> bool:
    """Make our library the Linux binary of a built FMU, with the resource it reads (atomically).

    False if the library cannot be compiled.
    """
    data = library if library is not None else library_bytes()
    if data is None:
        return False
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        resource = resource_member(z.read("modelDescription.xml"))
    binary = zipfile.ZipInfo(linux_member(*_identity(fmu)))
    binary.external_attr = 0o755 << 16
    binary.compress_type = zipfile.ZIP_DEFLATED
    new = {binary.filename: (binary, data), RESOURCE: resource}
    fd, tmp = tempfile.mkstemp(prefix=f".{fmu.name}.", dir=fmu.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                if item.filename in new:
                    zout.writestr(item, new.pop(item.filename)[1])
                else:
                    zout.writestr(item, zin.read(item.filename))
            for info, content in new.values():
                zout.writestr(info, content)
        os.replace(tmp, fmu)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return True
