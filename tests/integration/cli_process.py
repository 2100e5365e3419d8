"""``cable-cosim`` in a subprocess, as a user runs it, with the project importable."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, timeout: float = 300, **run_options: Any) -> subprocess.CompletedProcess:
    """``python -m master.cli ARGS``, its output captured as text; fails the test on a traceback.
    ``run_options`` go to :func:`subprocess.run` (``env`` defaults to this environment with the project on
    PYTHONPATH)."""
    run_options.setdefault("env", dict(os.environ, PYTHONPATH=str(ROOT)))
    proc = subprocess.run([sys.executable, "-m", "master.cli", *args], capture_output=True, text=True,
                          timeout=timeout, **run_options)
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc
