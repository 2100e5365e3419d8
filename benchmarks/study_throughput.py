"""Throughput of the study engine (master.studies.engine) on 1 and 2 local Dask workers.

Runs a subset of ``studies/robustness.toml`` (``--runs`` runs spread over its controllers and
scenarios, shortened to ``--stop-time``) as tasks on a LocalCluster of 1, then 2,
single-threaded worker processes, after one warm-up task per worker (process start and the
first FMU load are not counted). Prints runs per minute, the per-run cost (wall time x
workers / runs) against the runs' own loop-only time (``RunResult.timing["loop_s"]``, the
coupling loop without FMU set-up), and what an FMU instance costs per run: a fresh instance
(from the unpacked-FMU cache: instantiate, initialize, free) against ``fmi2Reset`` + initialize of a kept one.

    python -m benchmarks.study_throughput [--runs 20] [--stop-time 20] [--fmu-dir fmus]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

from master.studies.engine import PlannedRun


def _subset(n: int, stop_time: float, fmu_dir: str) -> list[PlannedRun]:
    from master.studies.spec import load_study

    study = load_study(Path(__file__).resolve().parents[1] / "studies" / "robustness.toml", fmu_dir)
    planned = study.runs()
    stride = max(1, len(planned) // n)
    return [dataclasses.replace(p, spec=p.spec.replace(stop_time=stop_time)) for p in planned[::stride][:n]]


def _throughput(specs: list[PlannedRun], workers: int, fmu_dir: str) -> tuple[float, list[dict]]:
    from dask.distributed import Client, LocalCluster

    from master.studies.engine import execute

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        warm = [dataclasses.replace(s, spec=s.spec.replace(stop_time=0.01)) for s in specs[:workers]]
        execute(warm, client, fmu_dir, False, lambda spec, out: None)
        done: list[dict] = []
        t0 = time.perf_counter()
        execute(specs, client, fmu_dir, False, lambda spec, out: done.append(out))
        return time.perf_counter() - t0, done


def _instance_costs(fmu_dir: str, n: int = 20) -> tuple[float, float]:
    """Seconds per run for a fresh plant + controller instance, and for fmi2Reset of kept ones."""
    from master.fmi import FmuInstance

    paths = [Path(fmu_dir) / "CablePlant.fmu", Path(fmu_dir) / "PidFontsm.fmu"]
    t0 = time.perf_counter()
    for _ in range(n):
        insts = [FmuInstance(p, name) for p, name in zip(paths, ("plant", "controller"))]
        for inst in insts:
            inst.initialize(0.0, 20.0, {})
        for inst in insts:
            inst.close()
    fresh = (time.perf_counter() - t0) / n
    insts = [FmuInstance(p, name) for p, name in zip(paths, ("plant", "controller"))]
    for inst in insts:
        inst.initialize(0.0, 20.0, {})
    t0 = time.perf_counter()
    for _ in range(n):
        for inst in insts:
            inst.reset()
            inst.initialize(0.0, 20.0, {})
    reset = (time.perf_counter() - t0) / n
    for inst in insts:
        inst.close()
    return fresh, reset


def main() -> None:
    from master.builder.fmus import build_all

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--fmu-dir", default="fmus")
    args = ap.parse_args()
    build_all(args.fmu_dir, log=None)
    specs = _subset(args.runs, args.stop_time, args.fmu_dir)
    print(f"{len(specs)} runs of robustness.toml, {args.stop_time:g} s each "
          f"({', '.join(sorted({s.spec.controller for s in specs}))})")
    rates = {}
    for workers in (1, 2):
        wall, done = _throughput(specs, workers, args.fmu_dir)
        loop = statistics.mean(o["timing"]["loop_s"] for o in done if "loop_s" in o["timing"])
        setup = statistics.mean(o["timing"]["setup_s"] for o in done if "setup_s" in o["timing"])
        per_run = wall * workers / len(specs)
        rates[workers] = 60.0 * len(specs) / wall
        print(f"  {workers} worker(s): {wall:6.1f} s, {rates[workers]:5.1f} runs/min; per-run cost {per_run:.3f} s "
              f"= {per_run / loop:.3f} x the loop-only time {loop:.3f} s (set-up {setup:.3f} s per run)")
    print(f"  2 workers / 1 worker: {rates[2] / rates[1]:.2f} x the throughput")
    fresh, reset = _instance_costs(args.fmu_dir)
    print(f"  FMU instances per run (plant + controller): fresh {1e3 * fresh:.1f} ms, "
          f"fmi2Reset + initialize {1e3 * reset:.1f} ms")


if __name__ == "__main__":
    main()
