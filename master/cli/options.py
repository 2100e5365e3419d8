"""The command-line options of one run, shared by ``run``, ``export-ssp`` and ``export-container``."""
from __future__ import annotations

import argparse
from typing import Any, NoReturn

from signal_fmu.reference import SCENARIOS

from ..config import COUPLINGS, FMI_VERSIONS, FMU_DIR, RunSpec, parse_set
from ..registry import controllers
from ..results.selection import FORMATS, OutputSelection

DEFAULTS = RunSpec()
COUPLING_HELP = ("gauss-seidel: the sampled controller's torque acts over the same step (the paper); jacobi: every "
                 "FMU steps on the previous exchange, as third-party engines run the FMU graph (one step of actuation "
                 "delay, TDE signals one step late, initial exchange at t = 0); dependency: outputs read and inputs "
                 "set in the order of the declared dependencies after every step, as OMSimulator's WC master does "
                 "(same result as gauss-seidel)")


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line: ``PROG: error: MESSAGE (PROG --help lists the
    options)``, exit status 2. ``--help`` still prints the whole usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} ({self.prog} --help lists the options)\n")


def count(text: str) -> int:
    """An argparse type: a whole number >= 1 (--jobs, --workers)."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: must be an integer >= 1")
    return n


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Adds "(default: ...)" to an option's help unless the help states it or the default is None."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default is None or "(default" in text:
            return text
        return super()._get_help_string(action) or text


def add_run_options(parser: argparse.ArgumentParser, coupling: bool = True, fmi: bool = False) -> None:
    """Add --controller, --scenario, --stop-time, --step, --tde-delay-steps, --coupling, --set and --fmu-dir.

    ``coupling=False`` leaves out --coupling, for commands whose coupling is fixed; ``fmi=True`` adds --fmi,
    for commands that can run the FMI 3.0 FMUs. The names of controllers and scenarios are checked by the run
    spec, which suggests the nearest one.
    """
    parser.add_argument("--controller", default=DEFAULTS.controller, metavar="NAME",
                        help=f"control law (FMU) to run: {', '.join(controllers())}")
    parser.add_argument("--scenario", default=DEFAULTS.scenario, metavar="NAME",
                        help=f"reference trajectory ({', '.join(SCENARIOS)}): sine = simulation one "
                             "(sin(pi t/6) + sin(pi t/8)), triangle = simulation two (amplitude 1 rad, period 8 s "
                             "by default)")
    parser.add_argument("--stop-time", type=float, default=DEFAULTS.stop_time, help="simulated time [s]")
    parser.add_argument("--step", type=float, default=DEFAULTS.step,
                        help="communication step h = controller sample period [s]")
    parser.add_argument("--tde-delay-steps", type=int, default=DEFAULTS.tde_delay_steps,
                        help="TDE delay L as a number of steps (L = n h, n >= 1)")
    if coupling:
        parser.add_argument("--coupling", default=DEFAULTS.coupling, choices=COUPLINGS, help=COUPLING_HELP)
    parser.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE",
                        help="override a parameter by its FMI name, e.g. --set controller.K_p[1]=50 --set plant.m2=1.5 "
                             "--set reference.period[1]=4 (repeatable; units as in 'cable-cosim info')")
    parser.add_argument("--fmu-dir", default=FMU_DIR, help="folder of the FMUs (built there if missing or stale)")
    if fmi:
        add_fmi_option(parser)


FMI_HELP = "FMI version of the FMUs: 2 (FMU_DIR) or 3 (FMU_DIR/fmi3, fmpy's FMI 3.0 API; the same results)"


def add_fmi_option(parser: argparse.ArgumentParser, default: int | None = DEFAULTS.fmi_version,
                   text: str = FMI_HELP) -> None:
    """Add --fmi, the FMI version of the FMUs that run; its value is checked where it is used (a one-line
    ConfigError, :func:`master.config.check_fmi_version`). ``text``: its help."""
    parser.add_argument("--fmi", type=_fmi_text, default=default, metavar="{" + ",".join(map(str, FMI_VERSIONS)) + "}",
                        help=text)


def _fmi_text(text: str) -> int | str:
    """--fmi's text as an int when it is one (else as given, for the check to name it)."""
    return int(text) if text.strip().isdigit() else text


def spec_from_args(args: argparse.Namespace, **fields: Any) -> RunSpec:
    """The RunSpec of the options of :func:`add_run_options`; ``fields`` sets the others (e.g. ``coupling``)."""
    fields.setdefault("coupling", getattr(args, "coupling", DEFAULTS.coupling))
    fields.setdefault("fmi_version", getattr(args, "fmi", DEFAULTS.fmi_version))
    return RunSpec(controller=args.controller, scenario=args.scenario, stop_time=args.stop_time, step=args.step,
                   tde_delay_steps=args.tde_delay_steps, overrides=parse_set(args.set), **fields)


def add_output_options(parser: argparse.ArgumentParser, what: str = "the run's data file") -> None:
    """Add --output-interval, --variables and --format: what ``what`` holds (:mod:`master.results.selection`)."""
    parser.add_argument("--output-interval", type=float, default=None, metavar="DT",
                        help=f"{what} holds the rows at t = k DT and the last row only; DT a whole multiple of the "
                             "step [s] (default: every step); metrics and figures use every step")
    parser.add_argument("--variables", nargs="+", default=None, metavar="NAME",
                        help=f"the columns of {what} (time is always kept): component.variable with or without an "
                             "index (plant.q: plant.q[1] and plant.q[2]) or a shell-style pattern ('controller.*'); "
                             "default: every column")
    parser.add_argument("--format", choices=FORMATS, default="csv",
                        help=f"the format of {what}: csv, or parquet (the same values, the units in its schema "
                             "metadata)")


def selection_from_args(args: argparse.Namespace) -> OutputSelection:
    """The output selection of the options of :func:`add_output_options`."""
    return OutputSelection(args.output_interval, tuple(args.variables or ()), args.format)
