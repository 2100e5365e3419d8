"""Command line of cable-cosim: ``cable-cosim {build,run,compare,info,export-ssp,export-container,env} ...``."""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError, DependencyError

if TYPE_CHECKING:
    from ..cosim import StopRequest
    from ..results.output import OutputProcess


class CliError(ConfigError):
    """An expected failure of a command: one line on stderr and exit 2."""


def check_folder(path: str, option: str) -> None:
    """Make sure ``path`` is, or can be created as, a folder this process can write in; else raise CliError.

    Nothing is created: the nearest existing folder on the path gets a
    temporary file, which is removed at once.
    """
    p = Path(path)
    what = f"{option} {path} is not allowed"
    if p.exists() and not p.is_dir():
        raise CliError(f"{what}: it is an existing file; give a folder")
    existing = next(a for a in (p, *p.parents) if a.exists())
    if not existing.is_dir():
        raise CliError(f"{what}: it cannot be created ({existing} is a file, not a folder)")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        where = "nothing can be written in it" if existing == p else f"it cannot be created in {existing}"
        raise CliError(f"{what}: {where} ({exc.strerror})") from None


def check_file_target(path: str, option: str) -> None:
    """Make sure the file ``path`` can be written (its folder made if missing), or raise CliError."""
    p = Path(path)
    if p.is_dir():
        raise CliError(f"{option} {path} is not allowed: it is an existing folder; give a file name")
    check_folder(str(p.parent), f"{option} {path}: its folder")


def check_paths(args) -> None:
    """Check every output path of the command (and the FMU of ``info``) before anything runs."""
    command = args.command
    if command in ("build", "run", "compare", "study"):
        check_folder(args.out, "--out")
    if command in ("run", "compare", "export-ssp", "export-container") or (command == "study" and args.fmu_dir):
        check_folder(args.fmu_dir, "--fmu-dir")
    if command in ("export-ssp", "export-container"):
        check_file_target(args.out, "--out")
    if command == "info":
        fmu = Path(args.fmu)
        if not fmu.exists():
            raise CliError(f"{args.fmu}: no such file")
        if not fmu.is_file():
            raise CliError(f"{args.fmu} is not allowed: it is a folder; give an .fmu file")
        if not zipfile.is_zipfile(fmu):
            raise CliError(f"{args.fmu} is not allowed: it is not an FMU (not a zip archive)")


@contextlib.contextmanager
def stop_on_signals(stop: StopRequest):
    """SIGINT and SIGTERM set ``stop`` (the run ends at the next step boundary); yields the signals caught.

    Further signals are only recorded, so the writing of the results is never
    cut short; the previous handlers are restored at the end.
    """
    caught: list[int] = []

    def handler(signum, frame):
        caught.append(signum)
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield caught
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def cmd_build(args) -> int:
    from ..build.fmus import build_all
    build_all(args.out, force=args.force)
    return 0


def cmd_run(args) -> int:
    from ..build.fmus import build_all
    from ..cosim import StopRequest, run
    from ..results.figures import config_title
    from ..results.files import CsvSink, RunDir, run_stem, write_run
    from ..results.output import OutputProcess
    from .options import config_from_args

    progress = {"auto": None, "on": True, "off": False}[args.progress]
    cfg = config_from_args(args, divergence_limit=args.divergence_limit, progress=progress)
    resolved = cfg.validate()  # before any build: bad input fails fast
    if args.name is not None and (not args.name or args.name.startswith(".") or "/" in args.name
                                  or args.name != args.name.strip()):
        raise CliError(f"--name {args.name!r} is not allowed: give a file stem without '/' or a leading '.'")
    entry = resolved.entry
    stop = StopRequest()
    # the CSV and the figure are written by a child process beside the loop (entry() forks it before the heavy
    # imports); it imports matplotlib and lays the figure out while the FMUs are checked and loaded and the loop runs
    output = args.output or OutputProcess(figure=not args.no_plot)
    output.expect_figure(None if args.no_plot else (cfg.n_steps() * cfg.step, config_title(resolved)))
    with output:
        t0 = time.perf_counter()
        build_all(args.fmu_dir, names={"CablePlant", entry.fmu}, log=lambda m: print(m, file=sys.stderr))
        build_check_s = time.perf_counter() - t0
        with RunDir(args.out) as work, stop_on_signals(stop) as caught:
            sink = CsvSink(work.path / "rows.csv", output, planned_rows=cfg.n_steps() + 1)
            result = run(resolved, sink=sink, stop=stop)
            during_run = list(caught)
            result.timing.update(build_check_s=build_check_s, csv_s=sink.close_s)
            paths = write_run(result, args.out, plot=not args.no_plot, metrics=sink.metrics(),
                              stem=args.name or run_stem(cfg), csv=sink.path, work=work.path, output=output)
    m = sink.metrics()
    if result.status == "interrupted" and during_run:
        print(f"interrupted by {signal.Signals(during_run[0]).name}: {result.message}; the {result.n_rows} "
              f"completed rows are in {paths['csv']}", file=sys.stderr)
    elif not result.ok:
        print(f"error: run {result.status}: {result.message}; the {result.n_rows} rows completed before that "
              f"are in {paths['csv']}", file=sys.stderr)
    if caught and not during_run:
        print(f"{signal.Signals(caught[0]).name} received while the results were written: they are complete",
              file=sys.stderr)
    sys.stderr.flush()
    sim = result.sim_time
    print(f"{entry.label} on the {cfg.scenario} reference: {cfg.stop_time:g} s at h = {cfg.step:g} s, "
          f"L = {cfg.tde_delay_steps} step(s), {cfg.coupling} coupling ({result.status})")
    for kind, p in paths.items():
        print(f"  {kind:5s} {p}")
    if m:
        if m["rms_e_steady[1]"] is None:
            print("  RMS tracking error: the run ends before the steady phase (t > 2 s); whole run: "
                  f"joint 1 {m['rms_e_all[1]']:.4e} rad, joint 2 {m['rms_e_all[2]']:.4e} rad")
        else:
            print(f"  RMS tracking error, steady phase t > 2 s: joint 1 {m['rms_e_steady[1]']:.4e} rad, "
                  f"joint 2 {m['rms_e_steady[2]']:.4e} rad")
        print(f"  max |tau|: joint 1 {m['max_abs_tau[1]']:.4g} N.m, joint 2 {m['max_abs_tau[2]']:.4g} N.m")
    print(f"  wall time {result.wall_time:.2f} s, real-time factor {sim / result.wall_time:.1f}x")
    if caught:
        return 128 + caught[0]
    return 0 if result.ok else 2


def cmd_compare(args) -> int:
    from ..studies.compare import compare

    summary = compare(out_dir=args.out, stop_time=args.stop_time, step=args.step,
                      tde_delay_steps=args.tde_delay_steps, coupling=args.coupling, fmu_dir=args.fmu_dir,
                      jobs=args.jobs, figures=not args.no_plot, log=lambda m: print(m, file=sys.stderr))
    failed = [r for r in summary["runs"] if r["status"] != "ok"]
    print(f"comparison of {len(summary['runs'])} runs written to {args.out} in {summary['wall_s']:.1f} s "
          f"({summary['jobs']} processes)")
    print(f"  report  {summary['report']}")
    print(f"  metrics {Path(args.out) / 'metrics.csv'} and metrics.md; {len(summary['figures'])} figures")
    for r in failed:
        print(f"error: {r['scenario']} {r['controller']}: {r['status']}: {r['message']}", file=sys.stderr)
    return 2 if failed else 0


def cmd_info(args) -> int:
    from fmpy import read_model_description

    try:
        md = read_model_description(args.fmu, validate=False)
    except Exception as exc:  # fmpy raises what the zip or XML reader raised
        raise CliError(f"{args.fmu} is not allowed: it is not a readable FMU ({exc})") from None
    print(f"{md.modelName}: {md.description or ''}")
    print(f"  FMI {md.fmiVersion} co-simulation, generated by {md.generationTool}")
    rows = []
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else "") or ""
        rows.append((v.name, v.causality, "" if v.start is None else str(v.start), unit, v.description or ""))
    widths = [max(len(r[i]) for r in rows + [("name", "causality", "default", "unit", "")]) for i in range(4)]
    head = ("name", "causality", "default", "unit", "description")
    for r in [head] + rows:
        print("  " + "  ".join(str(c).ljust(w) for c, w in zip(r[:4], widths)) + "  " + r[4])
    return 0


def make_parser() -> argparse.ArgumentParser:
    from ..cosim import COUPLINGS
    from ..export.portable import register_commands
    from ..studies.study import add_study_command
    from .options import DEFAULTS, HelpFormatter, add_run_options

    fmt = HelpFormatter
    p = argparse.ArgumentParser(prog="cable-cosim", formatter_class=fmt, description=(
        "Co-simulation of the adaptive PID-FONTSM control with time-delay estimation for a cable-driven "
        "2-DOF manipulator: plant and controllers as FMI 2.0 co-simulation FMUs, coupled by an fmpy master."))
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("build", formatter_class=fmt, help="build the FMUs (PythonFMU) into a folder")
    b.add_argument("--out", default="fmus", help="folder for the .fmu files")
    b.add_argument("--force", action="store_true", help="rebuild even if the FMUs are up to date")
    b.set_defaults(func=cmd_build)

    r = sub.add_parser("run", formatter_class=fmt, help="run one closed-loop co-simulation and write CSV/JSON/PNG")
    add_run_options(r)
    r.add_argument("--out", default="results", help="folder for <stem>.csv, <stem>.json, <stem>_tracking_error.png "
                   "(SIGINT/SIGTERM: the run stops at the next step, writes the completed rows and exits 130/143)")
    r.add_argument("--divergence-limit", type=float, default=DEFAULTS.divergence_limit,
                   help="stop the run when a link position exceeds this magnitude [rad]")
    r.add_argument("--name", metavar="STEM", default=None,
                   help="file stem of the results (default: <scenario>_<controller>, with _<8 hex digits> of the "
                        "--set overrides if any); a run that does not end ok writes <stem>_interrupted, "
                        "<stem>_failed or <stem>_diverged instead, never over a complete result")
    r.add_argument("--progress", nargs="?", const="on", choices=("auto", "on", "off"), default="auto",
                   help="progress bar on stderr: --progress or 'on' always, 'off' never, 'auto' when stderr is a "
                        "terminal and the run takes > 2 s")
    r.add_argument("--no-plot", action="store_true", help="do not write the tracking-error PNG")
    r.set_defaults(func=cmd_run)

    c = sub.add_parser("compare", formatter_class=fmt,
                       help="run the five controllers on both references (section 4): CSVs, metrics, figures, report")
    c.add_argument("--stop-time", type=float, default=DEFAULTS.stop_time, help="simulated time per run [s]")
    c.add_argument("--step", type=float, default=DEFAULTS.step, help="communication step h [s]")
    c.add_argument("--tde-delay-steps", type=int, default=DEFAULTS.tde_delay_steps, help="TDE delay L in steps")
    c.add_argument("--coupling", default=DEFAULTS.coupling, choices=COUPLINGS, help="coupling order")
    c.add_argument("--out", default="results/compare", help="output folder")
    c.add_argument("--fmu-dir", default=DEFAULTS.fmu_dir, help="folder of the FMUs (built there if missing/stale)")
    c.add_argument("--jobs", type=int, default=None, help="parallel processes (default: one per core)")
    c.add_argument("--no-plot", action="store_true", help="skip the figures")
    c.set_defaults(func=cmd_compare)

    i = sub.add_parser("info", formatter_class=fmt, help="list an FMU's variables with units and defaults")
    i.add_argument("fmu", help="path to an .fmu file")
    i.set_defaults(func=cmd_info)
    register_commands(sub)  # export-ssp, export-container, env
    add_study_command(sub)  # study
    return p


def main(argv: list[str] | None = None, output: OutputProcess | None = None) -> int:
    """Run the command of ``argv``; ``output``: the output process forked for a ``run`` (else it forks one),
    which the caller closes."""
    parser = make_parser()
    args = parser.parse_args(argv)
    args.output = output
    try:
        check_paths(args)
        return args.func(args)
    except (ConfigError, DependencyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        raise
    except OSError as exc:
        where = f" {exc.filename}" if exc.filename else ""
        print(f"error:{where} {exc.strerror or exc}", file=sys.stderr)
        return 2


def fork_output(figure: bool) -> OutputProcess | None:
    """The output process of a run, forked now; None if no process can be had (the run then tries again
    and reports why in one line)."""
    from ..results.output import OutputProcess

    try:
        return OutputProcess(figure=figure)
    except OSError:
        return None


def entry() -> None:
    """Console-script entry point: see :func:`master.fmi.hard_exit` for why it ends with os._exit.

    For ``run`` it forks the output process first, before the imports of the master and the command
    line, so that the child has that time to import matplotlib and lay the figure out (``--no-plot``
    spares it the import; the parsed options then tell it whether a figure is drawn).
    """
    argv = sys.argv[1:]
    output = None
    try:
        if argv[:1] == ["run"] and not {"-h", "--help"} & set(argv):
            output = fork_output(figure="--no-plot" not in argv)
        code = main(argv, output)
    except BrokenPipeError:  # the reader of stdout went away (e.g. '| head'): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 2
    except SystemExit as exc:  # argparse's --help and usage errors
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        if not isinstance(exc.code, int) and exc.code is not None:
            print(exc.code, file=sys.stderr)
    except KeyboardInterrupt:  # SIGINT while the command line and the master are imported
        print("error: interrupted", file=sys.stderr)
        code = 130
    finally:
        if output is not None:  # ended here whatever happened (it ignores the signals multiprocessing ends it by)
            output.close()
    from ..fmi import hard_exit
    hard_exit(code)

