"""Shared fixtures: the real FMUs are built once per test session with PythonFMU."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """A folder with every FMU freshly built from the working tree's sources."""
    from master.build import build_all

    out = tmp_path_factory.mktemp("fmus")
    build_all(out, force=True, log=None)
    return out
