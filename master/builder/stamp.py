"""An FMU's build stamp: the hash of the sources it was built from and of its bundled files.

``resources/cable_cosim_build.json`` records :func:`source_hash` (an FMU built from other sources
is stale and rebuilt) and :func:`content_hash`, the hash of the archive's own files (a corrupt or
edited FMU is rebuilt; :func:`verify_fmu`).
"""
from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET
import zipfile
import zlib
from pathlib import Path

from fmu_support import fmu_state

from . import kernels, native
from .layout import KERNELS, FmuSpec, carried, packages

BUILD_STAMP = f"resources/{fmu_state.BUILD_STAMP}"  # the FMU reads it from its resources folder
BUILD_FORMAT = 3


#: the tool that builds an FMU of each FMI version
BUILDER = {2: "pythonfmu", 3: "pythonfmu3"}


def source_hash(spec: FmuSpec) -> str:
    """Hash of what ``spec``'s FMU is built from: its FMI version and builder (PythonFMU, PythonFMU3) and that
    builder's version, the FMI library, the packages the FMU carries (their sources and compiled kernels) and
    the build's own modules."""
    from importlib.metadata import version

    h = hashlib.sha256()
    h.update(native.source_digest().encode())
    h.update(b"native" if native.library_bytes() is not None else b"stock")
    h.update(f"format {BUILD_FORMAT}".encode())
    h.update(f"fmi {spec.fmi_version}".encode())
    h.update(version(BUILDER[spec.fmi_version]).encode())
    h.update(spec.model_identifier.encode() + b"\0" + spec.script.name.encode())
    folders = packages()
    for name in carried(spec):
        d = folders[name]
        h.update(name.encode() + b"\0")
        for f in sorted(d.glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
        if (d / KERNELS).is_file():
            h.update(kernels.digest(d / KERNELS).encode())
    for f in sorted(Path(__file__).parent.glob("*.py")):
        h.update(f.read_bytes())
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
    """The build stamp of the FMU at ``path``, or None if it has none."""
    try:
        with zipfile.ZipFile(path) as z:
            return json.loads(z.read(BUILD_STAMP))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def is_stale(path: Path, digest: str) -> bool:
    """Whether the FMU at ``path`` was built from other sources than those of ``digest`` (:func:`source_hash`)."""
    stamp = fmu_stamp(path)
    return stamp is None or stamp.get("source_hash") != digest
