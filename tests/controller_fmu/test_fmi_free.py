"""The math and the FMUs' blocks import no FMI library: only the FMU wrappers (*_fmu.py, *_fmu3.py) and
fmu_support's slave.py (PythonFMU) and slave3.py (PythonFMU3) load pythonfmu, pythonfmu3 or fmpy."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FMI_GLUE = {"slave.py", "slave3.py"}
FMI_FREE = tuple(sorted(
    f"{pkg}.{f.stem}" for pkg in ("controller_fmu", "plant_fmu", "signal_fmu", "fmu_support")
    for f in (ROOT / pkg).glob("*.py")
    if not f.name.endswith(("_fmu.py", "_fmu3.py")) and f.name not in FMI_GLUE and f.name != "__init__.py"))


def test_the_fmi_free_modules_are_the_math():
    assert {"controller_fmu.pid_fontsm", "plant_fmu.dynamics", "signal_fmu.tde_buffer",
            "fmu_support.paramspec", "fmu_support.grid", "fmu_support.fmu_state", "fmu_support.block",
            "fmu_support.sampled", "controller_fmu.law_block", "plant_fmu.plant_block",
            "signal_fmu.tde_block"} <= set(FMI_FREE)


@pytest.mark.parametrize("module", FMI_FREE)
def test_module_imports_no_fmi_library(module):
    code = (f"import sys, {module}; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('fmpy', 'pythonfmu', 'pythonfmu3')); "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = (ROOT / (module.replace(".", "/") + ".py")).read_text()  # no lazy import either
    assert "import fmpy" not in text and "from fmpy" not in text, module
    assert "pythonfmu" not in text, module
