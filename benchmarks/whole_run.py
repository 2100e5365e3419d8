"""Benchmark: the whole ``cable-cosim run`` and ``compare`` commands against their loop time and the speed targets.

Run:  python benchmarks/whole_run.py [--repeat 3] [--compare-repeat 1] [--long-repeat 1] [--skip-compare]
      [--skip-long] [--root DIR] [--env-as-is]

Every figure comes from the real command line, one process per command: the ``cable-cosim`` console
script beside this Python (else ``python -m master.cli``), with ``PYTHONPATH`` set to ``--root`` (default:
this project), so that another checkout can be measured the same way. The FMUs are built once into a
temporary folder by that checkout's ``cable-cosim build`` and unpacked into the FMU cache by a short run
before anything is timed.

- ``run`` (20 s, sine, proposed law, CSV + JSON + PNG) and ``run --no-plot``: the command's wall time
  (best of --repeat), the loop time of the same run from its sidecar (``timing.loop_s``; the stepping is
  ``loop_s - sink_s``, ``sink_s`` being the time the loop spent handing rows to the CSV sink), and the
  targets "whole <= loop + 0.8 s" (PNG) and "whole <= loop + 0.4 s" (--no-plot), with the loop taken as
  the stepping (the issue's "loop" phase; its CSV is part of the 0.8 s) and, in brackets, as ``loop_s``;
- a phase table of the fastest run: Python's start and the imports of ``run`` (:data:`RUN_IMPORTS`, each measured
  in a process of its own), then the phases of the sidecar's ``timing`` that the checkout records, and the
  rest (files renamed, output printed, exit);
- ``compare`` (10 runs of 20 s on a local Dask cluster, figures, report): its wall time against
  1.3 x (the 10 runs' loop_s summed / cores) + 2 s;
- ``run --stop-time 200`` against 10.5 x the 20 s run, whole command and loop, with the peak resident
  memory of both (``ru_maxrss`` of the command as ``os.wait4`` reports it: its largest process,
  a drawing child included).

Also the machine and the load average at start and end: the machine is shared, so the figures move with it.
The commands run with Python's default of writing and reusing bytecode: ``PYTHONDONTWRITEBYTECODE`` is
dropped from their environment unless ``--env-as-is`` (with it, every start compiles the project's modules
of an editable install, about 0.1 s more per command).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the project root, for benchmarks.machine
from benchmarks.machine import cpu_model, load  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEM = "sine_pid_fontsm"
MARGIN_PNG, MARGIN_NO_PLOT = 0.8, 0.4  # s over the loop: the target of a whole run
LONG_FACTOR = 10.5  # 200 s against 20 s
# what `cable-cosim run` imports: the command line, then (after forking its output process) the master
RUN_IMPORTS = ("import master.cli, master.cli.run, master.builder.fmus, master.cosim, master.results.files, "
               "master.results.figures")


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


class Cli:
    """The command line of the checkout ``root``: each call is a process whose wall time and peak RSS are kept."""

    def __init__(self, root: Path, env_as_is: bool = False) -> None:
        script = Path(sys.executable).parent / "cable-cosim"
        self.prefix = [str(script)] if script.exists() else [sys.executable, "-m", "master.cli"]
        self.env = dict(os.environ, PYTHONPATH=str(root))
        if not env_as_is:  # Python's default: bytecode written and reused (else every start compiles every module)
            self.env.pop("PYTHONDONTWRITEBYTECODE", None)
        self.root = root

    def __call__(self, *args: str) -> tuple[float, float]:
        """Run ``cable-cosim ARGS``; return (wall time [s], peak RSS [MiB])."""
        t0 = time.perf_counter()
        proc = subprocess.Popen([*self.prefix, *args], env=self.env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, cwd=self.root)
        assert proc.stderr is not None
        err = proc.stderr.read()
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        code = os.waitstatus_to_exitcode(status)
        if code != 0:
            raise SystemExit(f"{' '.join(self.prefix + list(args))} exited with {code}:\n{err.decode()}")
        return wall, usage.ru_maxrss / 1024  # KiB on Linux

    def python(self, code: str, repeat: int) -> float:
        """The best wall time [s] of ``python -c CODE`` with this checkout on the path."""
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], env=self.env, check=True, cwd=self.root)
            best = min(best, time.perf_counter() - t0)
        return best


def timed_run(cli: Cli, fmus: str, out: Path, repeat: int, *args: str) -> dict:
    """The fastest of ``repeat`` runs: wall, peak RSS and the sidecar's timing."""
    best: dict = {}
    for _ in range(repeat):
        shutil.rmtree(out, ignore_errors=True)
        wall, rss = cli("run", "--fmu-dir", fmus, "--out", str(out), "--progress", "off", *args)
        (sidecar,) = out.glob(f"{STEM}*.json")  # the stem of a run with a non-default stop time has its hash
        timing = json.loads(sidecar.read_text())["timing"]
        if not best or wall < best["wall"]:
            best = {"wall": wall, "rss": rss, "timing": timing}
    t = best["timing"]
    best["loop"] = t["loop_s"]
    best["stepping"] = t["loop_s"] - t.get("sink_s", 0.0)
    return best


def report_run(label: str, r: dict, margin: float) -> None:
    whole, stepping, loop = r["wall"], r["stepping"], r["loop"]
    print(f"  {label:<22}whole {whole:6.2f} s   loop_s {loop:6.2f} s (stepping {stepping:5.2f} s, "
          f"CSV in the loop {loop - stepping:4.2f} s)   peak RSS {r['rss']:6.1f} MiB")
    print(f"  {'':<22}target whole <= loop + {margin:.1f} s: {whole - stepping:5.2f} s over the stepping "
          f"{verdict(whole <= stepping + margin)}  ({whole - loop:5.2f} s over loop_s "
          f"{verdict(whole <= loop + margin)})")


PHASES = (  # sidecar timing key -> what it is
    ("build_check_s", "FMU staleness check (build_all)"),
    ("setup_s", "FMU load and initialization"),
    ("stepping", "loop: stepping"),
    ("sink_s", "loop: rows handed to the CSV sink"),
    ("csv_s", "CSV finished after the loop"),
    ("figure_s", "figure (after the loop, as the command waits for it)"),
)


def phase_table(r: dict, start: float, imports: float) -> None:
    t = dict(r["timing"], stepping=r["stepping"])
    rows = [("Python start (python -c pass, own process)", start),
            ("imports: master.cli and what run imports (own process, less start)", imports - start)]
    rows += [(text, t[key]) for key, text in PHASES if key in t]
    rows.append(("rest: JSON, files renamed, output printed, exit", r["wall"] - sum(v for _, v in rows)))
    print("  phases of the fastest run with PNG (sidecar timing where the checkout records it):")
    for text, value in rows:
        print(f"    {text:<58}{value:7.3f} s")
    print(f"    {'whole command':<58}{r['wall']:7.3f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="runs of 20 s per figure (best of)")
    ap.add_argument("--compare-repeat", type=int, default=1, help="compare commands (best of)")
    ap.add_argument("--long-repeat", type=int, default=1, help="runs of 200 s (best of)")
    ap.add_argument("--skip-compare", action="store_true")
    ap.add_argument("--skip-long", action="store_true")
    ap.add_argument("--root", type=Path, default=ROOT, help="the checkout to measure")
    ap.add_argument("--env-as-is", action="store_true",
                    help="keep PYTHONDONTWRITEBYTECODE if it is set (default: Python's default, bytecode written)")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    cli = Cli(args.root.resolve(), args.env_as_is)
    print(f"machine: {cores} cores, {cpu_model()}, Python {platform.python_version()}")
    print(f"load average at start: {load()}")
    print(f"checkout: {cli.root}; command: {' '.join(cli.prefix)}; bytecode "
          + ("not written (PYTHONDONTWRITEBYTECODE: every start compiles the modules)"
             if cli.env.get("PYTHONDONTWRITEBYTECODE") else "written and reused (Python's default)"))
    with tempfile.TemporaryDirectory(prefix="whole_run_") as tmp:
        fmus, out = str(Path(tmp) / "fmus"), Path(tmp) / "out"
        cli("build", "--out", fmus)
        cli("run", "--fmu-dir", fmus, "--out", str(out), "--stop-time", "0.01", "--progress", "off")  # FMU cache

        print(f"cable-cosim run, 20 s, sine, pid_fontsm (best of {args.repeat}):")
        png = timed_run(cli, fmus, out, args.repeat)
        report_run("CSV + JSON + PNG", png, MARGIN_PNG)
        no_plot = timed_run(cli, fmus, out, args.repeat, "--no-plot")
        report_run("--no-plot", no_plot, MARGIN_NO_PLOT)
        start = cli.python("pass", args.repeat)
        imports = cli.python(RUN_IMPORTS, args.repeat)
        phase_table(png, start, imports)

        if not args.skip_compare:
            best: tuple[float, float, int, float, float] | None = None
            for _ in range(args.compare_repeat):
                cmp_out = Path(tmp) / "compare"
                shutil.rmtree(cmp_out, ignore_errors=True)
                wall, rss = cli("compare", "--fmu-dir", fmus, "--out", str(cmp_out))
                loops = [json.loads(p.read_text())["timing"]["loop_s"] for p in cmp_out.glob("*_*.json")
                         if p.name != "compare.json"]
                runs_s = json.loads((cmp_out / "compare.json").read_text())["wall_s"]
                if best is None or wall < best[0]:
                    best = (wall, sum(loops), len(loops), rss, runs_s)
            assert best is not None
            wall, loop_sum, n, rss, runs_s = best
            target = 1.3 * loop_sum / cores + 2.0
            print(f"cable-cosim compare ({n} runs of 20 s, figures, report; best of {args.compare_repeat}):")
            print(f"  whole {wall:6.2f} s; the runs' loop_s summed {loop_sum:6.2f} s, / {cores} cores = "
                  f"{loop_sum / cores:5.2f} s; target <= 1.3 x that + 2 s = {target:5.2f} s: {verdict(wall <= target)}")
            print(f"  until the last run ended (compare.json wall_s, cluster start included) {runs_s:6.2f} s, after it "
                  f"{wall - runs_s:5.2f} s (start-up, figures still drawing, report, exit); peak RSS {rss:6.1f} MiB")

        if not args.skip_long:
            long = timed_run(cli, fmus, out, args.long_repeat, "--stop-time", "200")
            print(f"cable-cosim run --stop-time 200 (best of {args.long_repeat}) against the 20 s run with PNG:")
            for what, key in (("whole", "wall"), ("loop_s", "loop")):
                ratio = long[key] / png[key]
                print(f"  {what:<7}{long[key]:7.2f} s against {png[key]:5.2f} s: {ratio:5.2f} x, target <= "
                      f"{LONG_FACTOR:g} x: {verdict(ratio <= LONG_FACTOR)}")
            print(f"  peak RSS {long['rss']:6.1f} MiB against {png['rss']:6.1f} MiB ({long['rss'] / png['rss']:.2f} x)")
    print(f"load average at end: {load()}")


if __name__ == "__main__":
    main()
