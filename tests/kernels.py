"""The compiled kernels of a package, built for the tests (skipped without numba)."""
from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest


def compiled_kernels(kernels: Path, folder: Path) -> ModuleType:
    """The extension ``master.kernels`` compiles from the module file ``kernels`` (cached), imported from ``folder``."""
    pytest.importorskip("numba", reason="numba (the 'fast' extra) compiles the kernels")
    from master.kernels import extension

    built = extension(kernels)
    assert built is not None, "numba is installed but the kernels did not compile"
    path = folder / built[0]
    path.write_bytes(built[1])
    spec = importlib.util.spec_from_file_location(f"{kernels.parent.name}_test._compiled", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
