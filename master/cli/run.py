"""``cable-cosim run``: one closed-loop co-simulation, written as CSV, JSON sidecar and figure."""
from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import time
from collections.abc import Iterator
from typing import Any

from ..cosim import StopRequest
from .options import DEFAULTS, HelpFormatter, add_output_options, add_run_options, selection_from_args, spec_from_args
from .paths import CliError


@contextlib.contextmanager
def stop_on_signals(stop: StopRequest) -> Iterator[list[int]]:
    """SIGINT and SIGTERM set ``stop`` (the run ends at the next step boundary); yields the signals caught.

    Further signals are only recorded, so the writing of the results is never
    cut short; the previous handlers are restored at the end.
    """
    caught: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        caught.append(signum)
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield caught
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def command_wall_time() -> float:
    """Seconds since this process started (the command's own wall time, its start-up included)."""
    try:
        import psutil

        return time.time() - psutil.Process().create_time()
    except Exception:  # no psutil: from the first import of the command line
        return time.perf_counter() - _IMPORTED


_IMPORTED = time.perf_counter()


def cmd_run(args: argparse.Namespace) -> int:
    from fmu_support.paramspec import flat_dict

    from ..cosim import columns, run
    from ..results.figures import config_title
    from ..results.files import CsvSink, RunDir, run_stem, write_run
    from ..results.output import OutputProcess
    from ..results.space import Need, check_space, is_no_space, no_space

    progress = {"auto": None, "on": True, "off": False}[args.progress]
    spec = spec_from_args(args, divergence_limit=args.divergence_limit)  # before any build: bad input fails fast
    if args.name is not None and (not args.name or args.name.startswith(".") or "/" in args.name
                                  or args.name != args.name.strip()):
        raise CliError(f"--name {args.name!r} is not allowed: give a file stem without '/' or a leading '.'")
    selection = selection_from_args(args)
    plan = selection.plan(columns(spec), spec.step)  # names and interval checked before anything runs
    need = Need(plan.rows_written(spec.n_steps() + 1), len(plan.columns(columns(spec))), selection.format)
    check_space(args.out, need)
    stop = StopRequest()
    # the CSV and the figure are written by a child process beside the loop (entry() forks it before the heavy
    # imports); it imports matplotlib and lays the figure out while the FMUs are checked and loaded and the loop runs
    output = args.output or OutputProcess(figure=not args.no_plot)
    output.expect_figure(None if args.no_plot else (spec.n_steps() * spec.step, config_title(spec)))
    with output:
        from ..builder.fmus import build_all
        from ..builder.layout import fmu_folder
        from ..results.units import column_units, missing_signal_fmus

        t0 = time.perf_counter()
        folder = fmu_folder(args.fmu_dir, spec.fmi_version)
        fmus = build_all(folder, names=("CablePlant", spec.controller_spec.fmu, *missing_signal_fmus(folder)),
                         log=lambda m: print(m, file=sys.stderr), fmi_version=spec.fmi_version)
        units = column_units(columns(spec), folder, spec)
        build_check_s = time.perf_counter() - t0
        try:
            with RunDir(args.out) as work, stop_on_signals(stop) as caught:
                sink = CsvSink(work.path / f"rows{selection.suffix}", output, planned_rows=spec.n_steps() + 1,
                               controller_params=flat_dict(spec.controller_params), plan=plan,
                               units={c: units[c] for c in plan.columns(columns(spec))})
                result = run(spec, fmu_paths=fmus, sink=sink, stop=stop, progress=progress)
                during_run = list(caught)
                result.timing.update(build_check_s=build_check_s, csv_s=sink.close_s)
                paths = write_run(result, args.out, plot=not args.no_plot, metrics=sink.metrics(),
                                  stem=args.name or run_stem(spec, selection), streamed=sink.path, work=work.path,
                                  output=output, units=units, selection=selection)
        except OSError as exc:  # the files are made in the run's own folder: a full disk replaced nothing
            if is_no_space(exc):
                raise no_space(args.out, need, "nothing was written into it, the earlier results are kept") from None
            raise
    m = sink.metrics()
    data = paths[selection.format]
    completed = f"{result.n_rows} completed row{'s' if result.n_rows != 1 else ''}"
    rows = f"the {completed}" if plan.full else f"{sink.rows_written} of the {completed}"
    if result.status == "interrupted" and during_run:
        print(f"interrupted by {signal.Signals(during_run[0]).name}: {result.message}; {rows} are in {data}",
              file=sys.stderr)
    elif not result.ok:
        print(f"error: run {result.status}: {result.message}; {rows} are in {data}, details in "
              f"{paths['json'].name}", file=sys.stderr)
    if caught and not during_run:
        print(f"{signal.Signals(caught[0]).name} received while the results were written: they are complete",
              file=sys.stderr)
    sys.stderr.flush()
    sim = result.sim_time
    print(f"{spec.controller_spec.label} on the {spec.scenario} reference: {spec.stop_time:g} s at h = "
          f"{spec.step:g} s, L = {spec.tde_delay_steps} step(s), {spec.coupling} coupling ({result.status})")
    for kind, p in paths.items():
        print(f"  {kind:5s} {p}")
    if m:
        if m["rms_e_steady[1]"] is None:
            print("  RMS tracking error: the run ends before the steady phase (t > 2 s); whole run: "
                  f"joint 1 {m['rms_e[1]']:.4e} rad, joint 2 {m['rms_e[2]']:.4e} rad")
        else:
            print(f"  RMS tracking error, steady phase t > 2 s: joint 1 {m['rms_e_steady[1]']:.4e} rad, "
                  f"joint 2 {m['rms_e_steady[2]']:.4e} rad")
        print(f"  max |tau|: joint 1 {m['max_abs_tau[1]']:.4g} N.m, joint 2 {m['max_abs_tau[2]']:.4g} N.m")
    loop = f", of which the loop {result.timing['loop_s']:.2f} s" if "loop_s" in result.timing else ""
    print(f"  wall time {command_wall_time():.2f} s (the simulation {result.wall_time:.2f} s{loop}), "
          f"real-time factor {sim / result.wall_time:.1f}x (simulated over the simulation's wall time)")
    if caught:
        return 128 + caught[0]
    return 0 if result.ok else 2


def register(subparsers: Any) -> None:
    r = subparsers.add_parser("run", formatter_class=HelpFormatter,
                              help="run one closed-loop co-simulation and write CSV/JSON/PNG")
    add_run_options(r, fmi=True)
    r.add_argument("--out", default="results", help="folder for <stem>.csv, <stem>.json, <stem>_tracking_error.png "
                   "(SIGINT/SIGTERM: the run stops at the next step, writes the completed rows and exits 130/143)")
    r.add_argument("--divergence-limit", type=float, default=DEFAULTS.divergence_limit,
                   help="stop the run when a link position exceeds this magnitude [rad]")
    r.add_argument("--name", metavar="STEM", default=None,
                   help="file stem of the results (default: <scenario>_<controller>, with _<8 hex digits> of the "
                        "configuration when any setting differs from the defaults); a run that does not end ok "
                        "writes <stem>_interrupted, <stem>_failed or <stem>_diverged instead, never over a complete "
                        "result")
    r.add_argument("--progress", nargs="?", const="on", choices=("auto", "on", "off"), default="auto",
                   help="progress bar on stderr: --progress or 'on' always, 'off' never, 'auto' when stderr is a "
                        "terminal and the run takes > 2 s")
    r.add_argument("--no-plot", action="store_true", help="do not write the tracking-error PNG")
    add_output_options(r)
    r.set_defaults(func=cmd_run)
