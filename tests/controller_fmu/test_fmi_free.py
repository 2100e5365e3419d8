"""The math imports no FMI library: only the FMU wrappers (*_fmu.py), controller_fmu/law_block.py and
fmu_support's block.py and the modules built on it load pythonfmu or fmpy."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FMI_GLUE = {"law_block.py", "block.py", "sampled.py", "continuous.py", "slave.py"}
FMI_FREE = tuple(sorted(
    f"{pkg}.{f.stem}" for pkg in ("controller_fmu", "plant_fmu", "signal_fmu", "fmu_support")
    for f in (ROOT / pkg).glob("*.py")
    if not f.name.endswith("_fmu.py") and f.name not in FMI_GLUE and f.name != "__init__.py"))


def test_the_fmi_free_modules_are_the_math():
    assert {"controller_fmu.pid_fontsm", "plant_fmu.dynamics", "signal_fmu.tde_buffer",
            "fmu_support.paramspec", "fmu_support.grid", "fmu_support.fmu_state"} <= set(FMI_FREE)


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
