"""The controller's compiled kernels, built once per test session (skipped without numba)."""
from __future__ import annotations

from pathlib import Path

import pytest

from controller_fmu import kernels
from tests.kernels import compiled_kernels


@pytest.fixture(scope="session")
def fast(tmp_path_factory):
    """controller_fmu.kernels compiled by master.builder.kernels (numba.pycc) as the FMUs carry it, imported
    privately."""
    return compiled_kernels(Path(kernels.__file__), tmp_path_factory.mktemp("controller_kernels"))
