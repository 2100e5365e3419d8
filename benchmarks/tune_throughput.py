"""Throughput of ``cable-cosim tune`` (master.studies.tune) on 1 and 2 local Dask workers.

Tunes one law (``--controller``, default the TDE-based SMC; every positive gain of the law over 0.5 .. 2 x
its Table 1 value, a narrow range so that nearly every trial runs its full stop time) with NSGA-II for
``--trials`` trials, each one training run of ``--stop-time`` on the sine, as ``run_tune`` does it:
Optuna's journal and trials.csv in a temporary folder, the FMUs shipped with the tasks. The cluster is
started and each worker has run one short warm-up task first (process start and the first FMU load are
not counted); the time counted is that of the trials (Table 1's point and the tuned trials), not the
report. Prints trials per minute on 1 and 2 workers, their ratio, and the cost per trial (wall time x
workers / trials) against the loop-only time of its run (``RunResult.timing["loop_s"]``: the coupling
loop without FMU set-up), with the machine and its load.

    python -m benchmarks.tune_throughput [--trials 40] [--stop-time 20] [--controller tde_smc] [--fmu-dir fmus]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.machine import cpu_model, load


def _tune(controller: str, trials: int, stop_time: float, fmu_dir: str) -> Any:
    from fmu_support.paramspec import flatten
    from master.registry import get_controller
    from master.studies.tune_file import parse_tune

    gains = [p.name for p in flatten(get_controller(controller).default_params()) if p.check in ("pos", "nonneg")]
    data = {"controllers": [controller], "trials": trials, "sampler": "nsga2", "seed": 1, "fmu_dir": fmu_dir,
            "population_size": max(2, min(50, trials // 4)),
            "train": {"scenarios": ["sine"], "stop_time": stop_time},
            "space": {controller: {f"controller.{g}": {"factor": [0.5, 2.0]} for g in gains}}}
    return parse_tune(data, "tune_throughput")


def _measure(controller: str, trials: int, stop_time: float, fmu_dir: str, workers: int) -> dict[str, float]:
    from dask.distributed import Client, LocalCluster

    from master.studies.engine import execute
    from master.studies.tune import run_tune

    tune = _tune(controller, trials, stop_time, fmu_dir)
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client, tempfile.TemporaryDirectory() as out:
        warm = tune.table1_runs(controller)[0]
        warm = dataclasses.replace(warm, spec=warm.spec.replace(stop_time=0.01))
        execute([warm] * workers, client, fmu_dir, False, lambda planned, outcome: None)
        run_tune(tune, client=client, out=out)
        timing = json.loads((Path(out) / "tune.json").read_text())["timing"]
    done = timing["trials_done"]  # Table 1's point and the tuned trials
    wall = timing["trials_wall_s"]
    loop = timing["loop_s_sum"] / timing["training_runs"]
    per_trial = wall * workers / done
    return {"trials": done, "wall": wall, "per_minute": 60.0 * done / wall, "per_trial": per_trial, "loop": loop}


def main() -> None:
    from master.builder.fmus import build_all
    from master.registry import get_controller

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--controller", default="tde_smc")
    ap.add_argument("--fmu-dir", default="fmus")
    args = ap.parse_args()
    build_all(args.fmu_dir, names={"CablePlant", get_controller(args.controller).fmu}, log=None)
    print(f"cable-cosim tune of {args.controller}: {args.trials} NSGA-II trials, one {args.stop_time:g} s sine "
          f"each; {cpu_model()}, load average {load()} before")
    rates = {}
    for workers in (1, 2):
        m = _measure(args.controller, args.trials, args.stop_time, args.fmu_dir, workers)
        rates[workers] = m["per_minute"]
        print(f"  {workers} worker(s): {m['trials']} trials in {m['wall']:6.1f} s, {m['per_minute']:5.1f} trials/min; "
              f"cost per trial {m['per_trial']:.3f} s = {m['per_trial'] / m['loop']:.3f} x the loop-only time "
              f"{m['loop']:.3f} s of its run")
    print(f"  2 workers / 1 worker: {rates[2] / rates[1]:.2f} x the trials per minute; load average {load()} after")


if __name__ == "__main__":
    main()
