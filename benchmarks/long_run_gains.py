"""Long-run behaviour of the two adaptive gains: Van's k_hat_2 vs the proposed k_hat_1.

Run:  python benchmarks/long_run_gains.py [--stop-time 60] [--scenario sine]

Prints, for both adaptive controllers, k_hat per joint at a few instants, and
the tracking-error RMS per 10 s window: does Van's non-decreasing gain keep
growing, and does the over-estimation degrade tracking as the paper argues?
"""
from __future__ import annotations

import argparse
import tempfile

import numpy as np

from master.builder.fmus import build_all
from master.config import RunSpec
from master.cosim import run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stop-time", type=float, default=60.0)
    ap.add_argument("--scenario", default="sine", choices=("sine", "triangle"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        build_all(tmp, names={"CablePlant", "PidFontsm", "PidNftsm"}, log=None)
        for ctrl in ("pid_fontsm", "pid_nftsm"):
            res = run(RunSpec(controller=ctrl, scenario=args.scenario, stop_time=args.stop_time), tmp,
                      progress=False)
            print(f"{ctrl} on {args.scenario}, {args.stop_time:g} s: status {res.status}, wall {res.wall_time:.1f} s")
            t = res.column("time")
            marks = [m for m in (1, 5, 10, 20, 30, 40, 50, 60, 80, 100, 120) if m <= t[-1]]
            for j in (1, 2):
                k = res.column(f"controller.k_hat[{j}]")
                at = "  ".join(f"t={m:g}: {k[int(round(m / 1e-3))]:.4g}" for m in marks)
                print(f"  k_hat[{j}]  {at}   max {k.max():.4g}")
            for j in (1, 2):
                e = res.column(f"reference.qd[{j}]") - res.column(f"plant.q[{j}]")
                windows = []
                for a in range(0, int(t[-1]), 10):
                    sel = (t > max(a, 2.0)) & (t <= a + 10)
                    windows.append(f"{a:g}-{a + 10:g}s: {np.sqrt(np.mean(e[sel] ** 2)):.3e}")
                print(f"  RMS e[{j}] per window  " + "  ".join(windows))


if __name__ == "__main__":
    from master.fmi import hard_exit
    main()
    hard_exit(0)  # PythonFMU 0.7.0 double free at exit: see master.fmi.hard_exit
