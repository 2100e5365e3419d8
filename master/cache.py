"""The per-user cache of cable-cosim: unpacked FMUs (``fmu``) and compiled code (``native``).

One folder, ``$CABLE_COSIM_CACHE`` if set, else ``$XDG_CACHE_HOME/cable-cosim``, else
``~/.cache/cable-cosim``. Each entry is keyed by the hash of what it was made from and written
under a temporary name, then renamed into place, so that concurrent processes share it safely and
an entry is never stale; deleting the folder only costs the time to make the entries again.
"""
from __future__ import annotations

import os
from pathlib import Path

#: the environment variable that moves the cache
ENV = "CABLE_COSIM_CACHE"


def cache_dir(kind: str) -> Path:
    """The cache folder of ``kind``: "fmu" (unpacked FMUs, by the sha256 of the archive) or "native" (the FMI
    library and the compiled kernels, by the hash of their sources, Python and compiler)."""
    root = os.environ.get(ENV)
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                            "cable-cosim")
    return Path(root) / kind
