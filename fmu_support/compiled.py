"""The compiled form of a package's fast kernels, or the kernels themselves (FMI-free).

A package's fast form lives in one module ``kernels.py``: plain functions over floats,
tuples and arrays that run as they are in any Python, and that ``master.builder.kernels``
compiles ahead of time with ``numba.pycc`` into the extension module ``_compiled`` of
the same package (for the functions the module lists in ``EXPORTS``) when numba is
installed at build time. The build puts that extension into the FMU; numba is not
needed where the FMU runs.

:func:`load` returns the extension when it imports here, exports every name and was
compiled from this very ``kernels.py`` (its ``source_hash()``), else the Python module.
So an FMU whose extension does not fit the host (another platform, Python or source)
runs the same functions in Python. The environment variable ``CABLE_COSIM_KERNELS=python``
selects the Python form everywhere.
"""
from __future__ import annotations

import hashlib
import importlib
import os
from types import ModuleType

#: the environment variable that selects the kernels: "python" (the Python form) or unset/"compiled"
ENV = "CABLE_COSIM_KERNELS"
#: the name of the compiled extension module inside the kernels' package
EXTENSION = "_compiled"


def source_hash(source: bytes) -> int:
    """The identity of a kernels module's source, as the compiled module's ``source_hash()`` returns it."""
    return int(hashlib.sha256(source).hexdigest()[:15], 16)


_chosen: dict[str, ModuleType] = {}  # kernels module name -> what load() chose the first time


def load(kernels: ModuleType) -> ModuleType:
    """``kernels``'s compiled extension if it fits this host and source, else ``kernels`` itself.

    Decided once per process and kernels module (an FMU's later instances may come from a
    folder where the first one's files no longer exist), unless ``CABLE_COSIM_KERNELS=python``.
    """
    if os.environ.get(ENV, "compiled") == "python":
        return kernels
    chosen = _chosen.get(kernels.__name__)
    if chosen is None:
        chosen = _chosen[kernels.__name__] = _find(kernels)
    return chosen


def _find(kernels: ModuleType) -> ModuleType:
    if not kernels.__package__ or not kernels.__file__:
        return kernels
    try:
        ext = importlib.import_module(f"{kernels.__package__}.{EXTENSION}")
        with open(kernels.__file__, "rb") as f:
            fits = ext.source_hash() == source_hash(f.read())
    except Exception:  # absent, built for another platform or Python, or unreadable: the Python form
        return kernels
    if not fits or not all(hasattr(ext, name) for name in kernels.EXPORTS):
        return kernels
    return ext

