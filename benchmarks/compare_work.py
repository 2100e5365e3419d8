"""Benchmark: the work of ``cable-cosim compare``, part by part, and the wall time it leaves room for.

Run:  python benchmarks/compare_work.py [--fmu-dir fmus] [--workers N]

Each part is the code ``compare`` runs, timed alone in one process (nothing else competing for the
cores), in the order compare runs it:

- the cluster start: a LocalCluster of N worker processes (default: one per core) until every worker
  has imported what a run needs;
- the 10 runs (``master.studies.study.execute_run``, one after another, reusing their FMU instances as a
  worker does), with their loop times ``loop_s``;
- the client's share of each run (``write_run``: CSV and sidecar, and the table kept for the figures);
- the 14 figures (``master.studies.compare.figure_png``), matplotlib's import counted once per worker.

It prints the target of compare, 1.3 x (the runs' loop_s summed / cores) + 2 s, with these
uncontended loop times, against the least wall time the parts allow: the cluster start plus all the
rest spread evenly over the cores, as if Dask cost nothing and every core were always busy.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the project root, for benchmarks.machine
from benchmarks.machine import cpu_model, load  # noqa: E402
from master.builder.fmus import build_all  # noqa: E402
from master.results.files import run_table, write_run  # noqa: E402
from master.results.metrics import metrics_of  # noqa: E402
from master.studies import compare as cmp  # noqa: E402
from master.studies.compare_report import FIGURES  # noqa: E402
from master.studies.engine import execute_run, fmu_payloads  # noqa: E402


def _import_run_modules() -> None:
    import master.cosim  # noqa: F401
    import master.studies.study  # noqa: F401


def cluster_start(workers: int) -> float:
    """Wall time [s] from creating a LocalCluster of ``workers`` processes until each has imported a run's modules."""
    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.wait_for_workers(workers)
        client.run(_import_run_modules)
        return time.perf_counter() - t0


def matplotlib_import() -> float:
    """Wall time [s] of importing matplotlib as a figure task does, in a fresh process that has the rest."""
    code = ("import time; from master.results import figures; from master.studies import study; "
            "t = time.perf_counter(); figures.import_matplotlib(); print(time.perf_counter() - t)")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    best = min(float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout) for _ in range(3))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fmu-dir", default="fmus")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    cores = args.workers
    print(f"machine: {os.cpu_count()} cores, {cpu_model()}, Python {sys.version.split()[0]}")
    print(f"load average at start: {load()}")
    build_all(args.fmu_dir)
    boot = cluster_start(cores)
    mpl = matplotlib_import()

    planned = cmp.run_specs()
    payloads = fmu_payloads(args.fmu_dir, {"CablePlant"} | {p.spec.controller_spec.fmu for p in planned})
    runs_s = loop_s = client_s = 0.0
    tables = {}
    with tempfile.TemporaryDirectory() as out:
        for p in planned:
            t0 = time.perf_counter()
            outcome = execute_run(p, payloads["CablePlant"], payloads[p.spec.controller_spec.fmu], True)
            t1 = time.perf_counter()
            result = outcome["result"]
            paths = write_run(result, out, plot=False, metrics=metrics_of(result))
            tables[(p.spec.scenario, p.spec.controller)] = (run_table(result), json.loads(paths["json"].read_text()))
            runs_s += t1 - t0
            loop_s += result.timing["loop_s"]
            client_s += time.perf_counter() - t1
    from master.results import figures
    figures.import_matplotlib()
    figures_s, n_figures = 0.0, 0
    for s in FIGURES:
        for index, (_, uses, _) in enumerate(cmp.scenario_figures(s)):
            runs = {c: tables[(s, c)] for c in cmp.paper_controllers() if c in uses and (s, c) in tables}
            t0 = time.perf_counter()
            cmp.figure_png(s, index, runs)
            figures_s += time.perf_counter() - t0
            n_figures += 1

    work = runs_s + client_s + figures_s + cores * mpl
    target = 1.3 * loop_s / cores + 2.0
    least = boot + work / cores
    print(f"the parts of cable-cosim compare, each alone in one process ({cores} workers):")
    print(f"  cluster start (until every worker has imported a run's modules)   {boot:6.2f} s")
    print(f"  {len(planned)} runs (execute_run), one after another                      {runs_s:6.2f} s "
          f"(loop_s summed {loop_s:5.2f} s)")
    print(f"  the client's share of the runs (CSV, sidecar, tables)             {client_s:6.2f} s")
    print(f"  {n_figures} figures (figure_png)                                        {figures_s:6.2f} s")
    print(f"  matplotlib's import, once per worker                              {mpl:6.2f} s x {cores}")
    print(f"least wall time: cluster start + the rest over {cores} cores = {boot:.2f} + {work:.2f} / {cores} = "
          f"{least:.2f} s")
    print(f"target: 1.3 x {loop_s:.2f} / {cores} + 2 = {target:.2f} s; the least wall time is "
          f"{'within' if least <= target else 'above'} it by {abs(target - least):.2f} s")
    print(f"load average at end: {load()}")


if __name__ == "__main__":
    main()
