"""The compiled kernels of a package, built for the tests (skipped without numba)."""
from __future__ import annotations

from pathlib import Path
from types import ModuleType

import pytest


def compiled_kernels(kernels: Path, folder: Path) -> ModuleType:
    """The extension ``master.builder.kernels`` compiles from the module file ``kernels`` (cached), imported from
    ``folder``."""
    pytest.importorskip("numba", reason="numba (the 'fast' extra) compiles the kernels")
    from master.builder.kernels import import_built

    module = import_built(kernels, folder)
    assert module is not None, "numba is installed but the kernels did not compile"
    return module
