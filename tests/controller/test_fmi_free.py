"""The math imports no FMI library: only the FMU wrappers (*_fmu.py, controller_slave.py, fmu_support's slave
support) load pythonfmu or fmpy."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FMI_FREE = (
    "controller_fmu.base", "controller_fmu.pid_fontsm", "controller_fmu.pid_nftsm", "controller_fmu.pid",
    "controller_fmu.tde_smc", "controller_fmu.fractional", "controller_fmu.adaptive",
    "plant_fmu.dynamics", "plant_fmu.params", "signal_fmu.reference", "signal_fmu.tde_buffer",
    "fmu_support.paramspec",
)


@pytest.mark.parametrize("module", FMI_FREE)
def test_module_imports_no_fmi_library(module):
    code = (f"import sys, {module}; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('fmpy', 'pythonfmu')); "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = (ROOT / (module.replace(".", "/") + ".py")).read_text()  # no lazy import either
    assert "import fmpy" not in text and "from fmpy" not in text, module
    assert "pythonfmu" not in text, module
