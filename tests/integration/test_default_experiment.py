"""Every FMU's DefaultExperiment (0 to 20 s, step 1 ms) runs in ``fmpy.simulate_fmu`` with its defaults.

fmpy takes the stop time and the step from the DefaultExperiment and keeps at most 1000
output points: it doubles the step until (stop - start) / step <= 1000, so 20 s at 1 ms is
run with communication steps of 32 ms. Each FMU runs in its own process, all at once.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from master.builder.layout import fmu_specs

pytestmark = pytest.mark.fmu

SIMULATE = """
import os, sys, fmpy
result = fmpy.simulate_fmu(sys.argv[1])
print(len(result), repr(float(result['time'][-1])), flush=True)
os._exit(0)
"""


def test_simulate_fmu_with_its_defaults_runs_every_fmu_to_the_stop_time(fmu_dir):
    procs = {name: subprocess.Popen([sys.executable, "-c", SIMULATE, str(fmu_dir / f"{name}.fmu")],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for name in fmu_specs()}
    rows, failed = {}, {}
    for name, p in procs.items():
        out, err = p.communicate(timeout=300)
        last = out.strip().splitlines()[-1] if out.strip() else ""
        if p.returncode != 0 or not last.endswith(" 20.0"):
            failed[name] = (err.strip() or last).splitlines()[-1] if (err.strip() or last) else p.returncode
        else:
            rows[name] = int(last.split()[0])
    assert not failed, failed
    assert set(rows.values()) == {626}  # t = 0, 32 ms, ..., 20 s
