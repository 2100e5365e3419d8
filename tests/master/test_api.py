"""The package's public API: every name of ``master.__all__`` resolves, and ``import master`` imports nothing heavy."""
from __future__ import annotations

import subprocess
import sys

import master


def test_every_public_name_resolves_to_what_it_documents():
    assert {"RunSpec", "run", "build_fmus", "run_study", "compare", "run_tune", "read_result", "controllers"} <= set(
        master.__all__)
    for name in master.__all__:
        assert getattr(master, name) is not None, name
    from master.builder.fmus import build_all
    from master.cosim import run
    assert master.run is run and master.build_fmus is build_all


def test_import_master_stays_cheap():
    code = "import sys, master; print(sorted(m for m in ('numpy', 'fmpy', 'dask', 'pandas') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
