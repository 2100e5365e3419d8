"""The command-line options of one run, shared by ``run``, ``export-ssp`` and ``export-container``."""
from __future__ import annotations

import argparse
import math
from typing import Any

from fmu_support.paramspec import flatten
from plant_fmu.params import PlantParams
from signal_fmu.reference import SCENARIOS

from ..cosim import COUPLINGS, ConfigError, RunConfig
from ..registry import controllers, get_controller

DEFAULTS = RunConfig()


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Adds "(default: ...)" to an option's help unless the help states it or the default is None."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default is None or "(default" in text:
            return text
        return super()._get_help_string(action)


def add_run_options(parser: argparse.ArgumentParser, coupling: bool = True) -> None:
    """Add --controller, --scenario, --stop-time, --step, --tde-delay-steps, --coupling, --set and --fmu-dir.

    ``coupling=False`` leaves out --coupling, for commands whose coupling is fixed.
    """
    parser.add_argument("--controller", default=DEFAULTS.controller, choices=list(controllers()),
                        help="control law (FMU) to run")
    parser.add_argument("--scenario", default=DEFAULTS.scenario, choices=sorted(SCENARIOS),
                        help="reference trajectory: sine = simulation one (sin(pi t/6) + sin(pi t/8)), "
                             "triangle = simulation two (amplitude 1 rad, period 8 s by default)")
    parser.add_argument("--stop-time", type=float, default=DEFAULTS.stop_time, help="simulated time [s]")
    parser.add_argument("--step", type=float, default=DEFAULTS.step,
                        help="communication step h = controller sample period [s]")
    parser.add_argument("--tde-delay-steps", type=int, default=DEFAULTS.tde_delay_steps,
                        help="TDE delay L as a number of steps (L = n h, n >= 1)")
    if coupling:
        parser.add_argument("--coupling", default=DEFAULTS.coupling, choices=COUPLINGS,
                            help="gauss-seidel: the sampled controller's torque acts over the same step (the paper); "
                                 "jacobi: every FMU steps on the previous exchange, as third-party engines run the "
                                 "FMU graph (one step of actuation delay, TDE signals one step late, initial exchange "
                                 "at t = 0); dependency: outputs read and inputs set in the order of the declared "
                                 "dependencies after every step, as OMSimulator's WC master does (same result as "
                                 "gauss-seidel)")
    parser.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE",
                        help="override a parameter by its FMI name, e.g. --set controller.K_p[1]=50 --set plant.m2=1.5 "
                             "--set reference.period[1]=4 (repeatable; units as in 'cable-cosim info')")
    parser.add_argument("--fmu-dir", default=DEFAULTS.fmu_dir,
                        help="folder of the FMUs (built there if missing or stale)")


def config_from_args(args: argparse.Namespace, **fields: Any) -> RunConfig:
    """The RunConfig of the options of :func:`add_run_options`; ``fields`` sets the other fields."""
    if "coupling" not in fields:
        fields["coupling"] = args.coupling
    return RunConfig(controller=args.controller, scenario=args.scenario, stop_time=args.stop_time, step=args.step,
                     tde_delay_steps=args.tde_delay_steps, overrides=parse_set(args.set, args.controller),
                     fmu_dir=args.fmu_dir, **fields)


def parse_set(items: list[str] | None, controller: str) -> dict[str, float | int]:
    """--set NAME=VALUE items as {name: number}: an int for an integer parameter, else a float."""
    out: dict[str, float | int] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise ConfigError(f"--set {item!r} is not allowed: write NAME=VALUE, e.g. --set controller.K_p[1]=50")
        if name in out:
            raise ConfigError(f"--set {name} is not allowed twice: give each parameter once")
        integer = _is_integer(name, controller)
        try:
            value: float | int = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise ConfigError(f"--set {name}={text!r} is not allowed: the value must be {kind}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"--set {name}={text!r} is not allowed: the value must be finite")
        out[name] = value
    return out


def _is_integer(name: str, controller: str) -> bool:
    """Whether ``name`` (COMPONENT.VARIABLE) is declared an integer parameter; unknown names count as real."""
    component, _, variable = name.partition(".")
    schemas: list[Any]
    if component == "plant":
        schemas = [PlantParams()]
    elif component == "controller" and controller in controllers():
        schemas = [get_controller(controller).default_params()]
    elif component == "reference":
        schemas = [reference() for reference in SCENARIOS.values()]
    else:
        return False
    return any(p.is_integer for params in schemas for p in flatten(params) if p.name == variable)
