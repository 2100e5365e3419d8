"""Benchmark: real-time factor of the closed loop through FMI, and where the time goes.

Run:  python benchmarks/closed_loop.py [--controller pid_fontsm] [--stop-time 20] [--repeat 3]

It prints, per 1 ms step:
- the whole co-simulation loop through fmpy and the two PythonFMU FMUs;
- the plant's math alone (the same RK4 steps with the recorded torques) and the control
  law alone (evaluate + commit on the recorded inputs), each in the form the FMUs run
  (compiled kernels when numba built them, see fmu_support/compiled.py) and in Python;
- the difference: master + FMI + PythonFMU overhead;
- an in-process loop without FMI (plant + law + TDE buffer in one interpreter, the FMUs' form).
Best of --repeat runs (the machine has 2 cores and other work: treat the figures
as +-10 %).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from types import ModuleType

import numpy as np

import controller_fmu.kernels
import plant_fmu.kernels
from controller_fmu.base import INPUT_NAMES
from master.builder.fmus import build_all
from master.builder.kernels import import_built
from master.config import RunSpec
from master.cosim import RunResult, run
from master.registry import get_controller
from plant_fmu.dynamics import CablePlantModel
from signal_fmu.tde_buffer import TdeBuffer


def inputs_matrix(res: RunResult) -> np.ndarray:
    cols = []
    for n in INPUT_NAMES:
        comp = "reference" if n.startswith(("qd", "dqd", "ddqd")) else ("tde" if "delayed" in n else "plant")
        cols.append(res.column(f"{comp}.{n}"))
    return np.column_stack(cols)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="pid_fontsm")
    ap.add_argument("--scenario", default="sine")
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    entry = get_controller(args.controller)
    with tempfile.TemporaryDirectory() as tmp:
        build_all(tmp, names={"CablePlant", entry.fmu}, log=None)
        cfg = RunSpec(controller=args.controller, scenario=args.scenario, stop_time=args.stop_time)
        runs = [run(cfg, tmp, progress=False) for _ in range(args.repeat)]
    for r in runs:
        assert r.ok, r.message
    res = runs[-1]
    n = cfg.n_steps()
    h = cfg.step
    loop = min(r.timing["loop_s"] for r in runs)
    wall = min(r.wall_time for r in runs)
    tau = np.column_stack([res.column("controller.tau[1]"), res.column("controller.tau[2]")]).tolist()
    x_in = inputs_matrix(res)

    with tempfile.TemporaryDirectory() as tmp:
        plant_fast = import_built(plant_fmu.kernels.__file__, tmp) or plant_fmu.kernels
        law_fast = import_built(controller_fmu.kernels.__file__, tmp) or controller_fmu.kernels

    def time_plant(fast: ModuleType) -> float:
        plant = CablePlantModel(cfg.plant, fast=fast)
        t0 = time.perf_counter()
        for k in range(n):
            plant.step(k * h, h, tau[k][0], tau[k][1])
        return time.perf_counter() - t0

    def time_law(fast: ModuleType) -> float:
        law = entry.law(cfg.controller_params, h, fast=fast)
        rows = x_in[:n].tolist()
        t0 = time.perf_counter()
        for r in rows:
            law.evaluate(r)
            law.commit()
        return time.perf_counter() - t0

    def time_in_process() -> float:
        plant = CablePlantModel(cfg.plant, fast=plant_fast)
        law = entry.law(cfg.controller_params, h, fast=law_fast)
        tde = TdeBuffer(cfg.tde_delay_steps, h)
        ref = cfg.reference.evaluate(np.arange(n + 1) * h).tolist()
        t0 = time.perf_counter()
        for k in range(n):
            s = plant.state
            tde.push_dq(k, s[2], s[3])
            y = law.evaluate(ref[k] + [s[0], s[1], s[2], s[3]] + list(tde.delayed(k)))
            law.commit()
            tde.push_tau(k, y[0], y[1])
            plant.step(k * h, h, y[0], y[1])
        return time.perf_counter() - t0

    form = "compiled" if law_fast is not controller_fmu.kernels else "Python (numba not installed)"
    plant_s = min(time_plant(plant_fast) for _ in range(args.repeat))
    law_s = min(time_law(law_fast) for _ in range(args.repeat))
    plant_py = min(time_plant(plant_fmu.kernels) for _ in range(args.repeat))
    law_py = min(time_law(controller_fmu.kernels) for _ in range(args.repeat))
    inproc_s = min(time_in_process() for _ in range(args.repeat))
    us = lambda s: 1e6 * s / n  # noqa: E731
    sim = args.stop_time
    print(f"closed loop: {entry.label}, {args.scenario}, {sim:g} s at h = {h * 1e3:g} ms ({n} steps), "
          f"plant n_substeps = {cfg.plant.n_substeps}")
    print(f"  {'through FMI (fmpy + PythonFMU), loop only':44s} {us(loop):7.1f} us/step   "
          f"real-time factor {sim / loop:6.1f}x")
    print(f"  {'  whole run incl. FMU load and setup':44s} {us(wall):7.1f} us/step   "
          f"real-time factor {sim / wall:6.1f}x")
    print(f"  kernels: {form}")
    print(f"  {'  plant math (RK4 sub-steps)':44s} {us(plant_s):7.1f} us/step   {100 * plant_s / loop:5.1f} %   "
          f"(Python form {us(plant_py):.1f})")
    print(f"  {'  controller law (evaluate + commit)':44s} {us(law_s):7.1f} us/step   {100 * law_s / loop:5.1f} %   "
          f"(Python form {us(law_py):.1f})")
    over = loop - plant_s - law_s
    print(f"  {'  master + FMI + PythonFMU overhead':44s} {us(over):7.1f} us/step   {100 * over / loop:5.1f} %")
    print(f"  {'in-process loop, no FMI':44s} {us(inproc_s):7.1f} us/step   "
          f"real-time factor {sim / inproc_s:6.1f}x")


if __name__ == "__main__":
    from master.fmi import hard_exit
    main()
    hard_exit(0)  # PythonFMU 0.7.0 double free at exit: see master.fmi.hard_exit
