"""Command line of cable-cosim: ``cable-cosim {build,run,info} ...``."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from signal_fmu.reference import SCENARIOS

from .controllers import CONTROLLERS
from .cosim import COUPLINGS, ConfigError, RunConfig

DEFAULTS = RunConfig()


def _parse_set(items: list[str] | None, controller: str, scenario: str) -> dict[str, float | int]:
    """--set NAME=VALUE items -> {name: number}; integer parameters parsed as int."""
    from fmu_support.paramspec import flatten
    from plant_fmu.params import PlantParams

    integer_names = {f"plant.{p.name}" for p in flatten(PlantParams()) if p.is_integer}
    if controller in CONTROLLERS:
        integer_names |= {f"controller.{p.name}" for p in flatten(CONTROLLERS[controller].law.Params())
                          if p.is_integer}
    out: dict[str, float | int] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise ConfigError(f"--set {item!r} is not allowed: write NAME=VALUE, e.g. --set controller.K_p[1]=50")
        try:
            value: float | int = int(text) if name in integer_names else float(text)
        except ValueError:
            kind = "an integer" if name in integer_names else "a number"
            raise ConfigError(f"--set {name}={text!r} is not allowed: the value must be {kind}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"--set {name}={text!r} is not allowed: the value must be finite")
        out[name] = value
    return out


def cmd_build(args) -> int:
    from .build import build_all
    build_all(args.out, force=args.force)
    return 0


def cmd_run(args) -> int:
    from .build import build_all
    from .cosim import run
    from .results import tracking_metrics, write_run

    cfg = RunConfig(controller=args.controller, scenario=args.scenario, stop_time=args.stop_time, step=args.step,
                    tde_delay_steps=args.tde_delay_steps, coupling=args.coupling,
                    overrides=_parse_set(args.set, args.controller, args.scenario), fmu_dir=args.fmu_dir,
                    divergence_limit=args.divergence_limit, progress=None if args.progress == "auto"
                    else args.progress == "on")
    cfg.validate()  # before any build: bad input fails fast
    entry = CONTROLLERS[cfg.controller]
    build_all(args.fmu_dir, names={"CablePlant", entry.fmu}, log=lambda m: print(m, file=sys.stderr))
    result = run(cfg)
    paths = write_run(result, args.out, plot=not args.no_plot)
    sim = result.data[-1, 0] if len(result.data) else 0.0
    print(f"{entry.label} on the {cfg.scenario} reference: {cfg.stop_time:g} s at h = {cfg.step:g} s, "
          f"L = {cfg.tde_delay_steps} step(s), {cfg.coupling} coupling")
    for kind, p in paths.items():
        print(f"  {kind:5s} {p}")
    if len(result.data):
        m = tracking_metrics(result)
        if m["rms_e_steady[1]"] is None:
            print("  RMS tracking error: the run ends before the steady phase (t > 2 s); whole run: "
                  f"joint 1 {m['rms_e_all[1]']:.4e} rad, joint 2 {m['rms_e_all[2]']:.4e} rad")
        else:
            print(f"  RMS tracking error, steady phase t > 2 s: joint 1 {m['rms_e_steady[1]']:.4e} rad, "
                  f"joint 2 {m['rms_e_steady[2]']:.4e} rad")
        print(f"  max |tau|: joint 1 {m['max_abs_tau[1]']:.4g} N.m, joint 2 {m['max_abs_tau[2]']:.4g} N.m")
    print(f"  wall time {result.wall_time:.2f} s, real-time factor {sim / result.wall_time:.1f}x")
    if not result.ok:
        print(f"error: run {result.status}: {result.message}\n  the CSV holds the {len(result.data)} rows "
              f"completed before that", file=sys.stderr)
        return 2
    return 0


def cmd_compare(args) -> int:
    from .compare import compare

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

    md = read_model_description(args.fmu, validate=False)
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
    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = argparse.ArgumentParser(prog="cable-cosim", formatter_class=fmt, description=(
        "Co-simulation of the adaptive PID-FONTSM control with time-delay estimation for a cable-driven "
        "2-DOF manipulator: plant and controllers as FMI 2.0 co-simulation FMUs, coupled by an fmpy master."))
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("build", formatter_class=fmt, help="build the FMUs (PythonFMU) into a folder")
    b.add_argument("--out", default="fmus", help="folder for the .fmu files")
    b.add_argument("--force", action="store_true", help="rebuild even if the FMUs are up to date")
    b.set_defaults(func=cmd_build)

    r = sub.add_parser("run", formatter_class=fmt, help="run one closed-loop co-simulation and write CSV/JSON/PNG")
    r.add_argument("--controller", default=DEFAULTS.controller, choices=sorted(CONTROLLERS),
                   help="control law (FMU) to run")
    r.add_argument("--scenario", default=DEFAULTS.scenario, choices=sorted(SCENARIOS),
                   help="reference trajectory: sine = simulation one (sin(pi t/6) + sin(pi t/8)), "
                        "triangle = simulation two (amplitude 1 rad, period 8 s by default)")
    r.add_argument("--stop-time", type=float, default=DEFAULTS.stop_time, help="simulated time [s]")
    r.add_argument("--step", type=float, default=DEFAULTS.step,
                   help="communication step h = controller sample period [s]")
    r.add_argument("--tde-delay-steps", type=int, default=DEFAULTS.tde_delay_steps,
                   help="TDE delay L as a number of steps (L = n h, n >= 1)")
    r.add_argument("--coupling", default=DEFAULTS.coupling, choices=COUPLINGS,
                   help="gauss-seidel: the sampled controller's torque acts over the same step (the paper); "
                        "jacobi: every FMU steps on the previous exchange, as third-party engines run the FMU graph "
                        "(one step of actuation delay, TDE signals one step late, initial exchange at t = 0)")
    r.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE",
                   help="override a parameter by its FMI name, e.g. --set controller.K_p[1]=50 --set plant.m2=1.5 "
                        "--set reference.period[1]=4 (repeatable; units as in 'cable-cosim info')")
    r.add_argument("--out", default="results", help="folder for <scenario>_<controller>.csv/.json/.png")
    r.add_argument("--fmu-dir", default=DEFAULTS.fmu_dir, help="folder of the FMUs (built there if missing or stale)")
    r.add_argument("--divergence-limit", type=float, default=DEFAULTS.divergence_limit,
                   help="stop the run when a link position exceeds this magnitude [rad]")
    r.add_argument("--progress", choices=("auto", "on", "off"), default="auto",
                   help="progress bar on stderr (auto: when stderr is a terminal and the run takes > 2 s)")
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
    from .portable import register_commands; register_commands(sub)  # export-ssp, export-container, env
    return p


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def entry() -> None:
    """Console-script entry point: see :func:`master.fmi.hard_exit` for why it ends with os._exit."""
    try:
        code = main()
    except SystemExit as exc:  # argparse's --help and usage errors
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        if not isinstance(exc.code, int) and exc.code is not None:
            print(exc.code, file=sys.stderr)
    from .fmi import hard_exit
    hard_exit(code)


if __name__ == "__main__":
    entry()
