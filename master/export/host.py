"""The environment a native (non-Python) FMI host needs to load the project's FMUs (:func:`native_env`)."""
from __future__ import annotations

import os
import sys
import sysconfig
from pathlib import Path


def libpython_path() -> Path | None:
    """The shared libpython of this interpreter (its soname, e.g. libpython3.11.so.1.0), if it has one."""
    libdirs = [d for d in (sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")) if d]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        libdirs.append(os.path.join(sys.base_prefix, "lib", multiarch))
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if not name or ".so" not in name:
            continue
        for d in libdirs:
            candidate = Path(d) / name
            if candidate.exists():
                return candidate
    return None


def native_env() -> dict[str, str]:
    """Environment variables for a native FMI host that loads this project's PythonFMU FMUs.

    - ``LD_PRELOAD``: the FMUs' binary (PythonFMU's ``libpythonfmu-export``) is not linked
      against libpython; it expects the Python C API in the process. A Python host has it;
      a native host must preload this interpreter's shared libpython (else loading fails
      with ``undefined symbol``).
    - ``PYTHONHOME``: PythonFMU starts the embedded interpreter with the program name
      ``./PythonFMU``, so it cannot derive its prefix from an executable; this points it to
      this installation's standard library (without it, a pyenv Python fails with
      ``No module named 'math'``).
    - ``PYTHONPATH``: this interpreter's site-packages, where numpy is (the FMUs' code
      imports numpy; pythonfmu itself is not needed at run time).
    - ``PYTHONNOUSERSITE``/``PYTHONDONTWRITEBYTECODE``: isolation from a user's site and no
      ``__pycache__`` written into the extracted FMUs.
    """
    env: dict[str, str] = {}
    lib = libpython_path()
    if lib is not None:
        env["LD_PRELOAD"] = str(lib)
    env["PYTHONHOME"] = sys.base_prefix if sys.base_prefix == sys.base_exec_prefix else \
        f"{sys.base_prefix}:{sys.base_exec_prefix}"
    paths = []
    for key in ("purelib", "platlib"):
        p = sysconfig.get_paths()[key]
        if p not in paths:
            paths.append(p)
    import numpy
    np_site = str(Path(numpy.__file__).resolve().parents[1])
    if np_site not in paths:
        paths.append(np_site)
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env["PYTHONNOUSERSITE"] = "1"
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env
