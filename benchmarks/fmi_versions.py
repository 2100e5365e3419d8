"""Benchmark: the closed loop through the FMI 2.0 FMUs and through the FMI 3.0 ones.

Run:  python benchmarks/fmi_versions.py [--controller pid_fontsm] [--stop-time 20] [--repeat 3]

It builds both versions into a temporary folder and prints, per coupling, the loop time per
1 ms step of ``master.cosim.run`` through fmpy's FMI 2.0 API and through its FMI 3.0 API
(the controller in Event Mode: fmi3EnterEventMode, set, get, fmi3UpdateDiscreteStates,
fmi3EnterStepMode, fmi3DoStep), and whether the two tables are bit-identical. Best of
--repeat runs (the machine has 2 cores and other work: treat the figures as +-10 %).
"""
from __future__ import annotations

import argparse
import tempfile

import numpy as np

from master.builder.fmus import build_all
from master.builder.layout import fmu_folder
from master.config import COUPLINGS, RunSpec
from master.cosim import run
from master.registry import get_controller


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="pid_fontsm")
    ap.add_argument("--scenario", default="sine")
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    names = {"CablePlant", get_controller(args.controller).fmu}
    with tempfile.TemporaryDirectory() as tmp:
        for version in (2, 3):
            build_all(fmu_folder(tmp, version), names=names, log=None, fmi_version=version)
        print(f"{args.controller}, {args.scenario}, {args.stop_time:g} s at 1 ms; loop time per step, best of "
              f"{args.repeat}")
        for coupling in COUPLINGS:
            spec = RunSpec(controller=args.controller, scenario=args.scenario, stop_time=args.stop_time,
                           coupling=coupling)
            best, tables = {}, {}
            for version in (2, 3):
                results = [run(spec.replace(fmi_version=version), tmp, progress=False) for _ in range(args.repeat)]
                assert all(r.ok for r in results), [r.message for r in results]
                best[version] = min(r.timing["loop_s"] for r in results) / spec.n_steps()
                tables[version] = results[-1].data
            same = np.array_equal(tables[2], tables[3])
            print(f"  {coupling:13s} FMI 2.0 {best[2] * 1e6:6.1f} us   FMI 3.0 {best[3] * 1e6:6.1f} us   "
                  f"({best[3] / best[2]:.2f}x)   tables bit-identical: {same}")


if __name__ == "__main__":
    main()
