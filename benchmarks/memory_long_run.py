"""Benchmark: peak resident memory of ``cable-cosim run`` against the simulated time.

Run:  python benchmarks/memory_long_run.py [--short 2] [--long 200] [--plot]

Each run is its own ``python -m master.cli run`` process; its peak RSS is the
``ru_maxrss`` that ``os.wait4`` reports for it. The rows are streamed to the
CSV in blocks, and the figure (--plot) reads back at most
``master.results.FIGURE_ROWS`` rows of its columns, so the peak should not grow
with the run's length either way.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from master.builder.fmus import build_all

ROOT = Path(__file__).resolve().parents[1]


def peak_rss(fmu_dir: str, out: str, stop_time: float, plot: bool) -> tuple[float, float]:
    """(peak RSS [MiB], wall time [s]) of one run process."""
    cmd = [sys.executable, "-m", "master.cli", "run", "--fmu-dir", fmu_dir, "--out", out, "--progress", "off",
           "--stop-time", f"{stop_time:g}"] + ([] if plot else ["--no-plot"])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited with {proc.returncode}")
    return usage.ru_maxrss / 1024, time.perf_counter() - t0  # ru_maxrss in KiB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", type=float, default=2.0, help="simulated time of the short run [s]")
    ap.add_argument("--long", type=float, default=200.0, help="simulated time of the long run [s]")
    ap.add_argument("--plot", action="store_true", help="write the figure too")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = str(Path(tmp) / "fmus")
        build_all(fmu_dir, log=None)
        peak_rss(fmu_dir, tmp, 0.01, args.plot)  # unpack the FMUs into the cache first
        rows = []
        for stop in (args.short, args.long):
            rss, wall = peak_rss(fmu_dir, tmp, stop, args.plot)
            rows.append(rss)
            print(f"  {stop:7g} s simulated ({round(stop / 1e-3) + 1:>8d} rows): peak RSS {rss:7.1f} MiB, "
                  f"wall {wall:6.1f} s")
        print(f"  long / short: {rows[1] / rows[0]:.3f}{'' if args.plot else ' (--no-plot)'}")


if __name__ == "__main__":
    main()
