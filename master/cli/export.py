"""``cable-cosim export-ssp``, ``export-container`` and ``env``: the loop for other FMI tools."""
from __future__ import annotations

import argparse
import os
import shlex
import sys
from typing import Any

from .options import HelpFormatter, add_fmi_option, add_run_options, spec_from_args
from .paths import CliError


def cmd_export_ssp(args: argparse.Namespace) -> int:
    from ..export.ssp import export_ssp

    cfg = spec_from_args(args, coupling="jacobi")
    path = export_ssp(cfg, args.out, args.fmu_dir, log=lambda m: print(m, file=sys.stderr))
    print(f"wrote {path}: {cfg.controller} on the {cfg.scenario} reference, {cfg.stop_time:g} s at h = {cfg.step:g} s,"
          f" L = {cfg.tde_delay_steps} step(s), the FMI {cfg.fmi_version}.0 FMUs; matches 'cable-cosim run --coupling "
          "jacobi' with the same options")
    return 0


def cmd_export_container(args: argparse.Namespace) -> int:
    from ..export.container import export_container

    cfg = spec_from_args(args, coupling="jacobi")
    if cfg.fmi_version != 2:
        raise CliError(f"--fmi {cfg.fmi_version} is not allowed for export-container: the container "
                       "(fmu-manipulation-toolbox) is built of the FMI 2.0 FMUs only; export-ssp --fmi 3 exports the "
                       "loop with the FMI 3.0 FMUs")
    path = export_container(cfg, args.out, args.fmu_dir, log=lambda m: print(m, file=sys.stderr), mt=args.mt)
    print(f"wrote {path}: container FMU of the loop ({cfg.controller}, {cfg.scenario}), internal step "
          f"{cfg.step:g} s; run it with a communication step that is a multiple of it")
    return 0


def cmd_env(args: argparse.Namespace) -> int:
    from ..export.host import native_env

    env = native_env()
    if "LD_PRELOAD" not in env:
        print("warning: this Python has no shared libpython; a native host cannot load PythonFMU FMUs with it "
              "(use a Python built with --enable-shared)", file=sys.stderr)
    command = list(args.command or [])
    if command and command[0] == "--":
        command = command[1:]
    if command:  # run the host with the environment (replaces this process)
        full = dict(os.environ)
        full.update(env)
        sys.stdout.flush()
        try:
            os.execvpe(command[0], command, full)
        except OSError as exc:
            print(f"error: cannot run {command[0]!r}: {exc}", file=sys.stderr)
            return 127
    for k, v in env.items():
        print(f"export {k}={shlex.quote(v)}" if args.format == "sh" else f"{k}={v}")
    return 0


def register(subparsers: Any) -> None:
    """Add the export-ssp, export-container and env subcommands to cable-cosim's parser."""
    fmt = HelpFormatter
    s = subparsers.add_parser("export-ssp", formatter_class=fmt,
                              help="write the closed loop as an SSP 1.0 archive for other FMI tools")
    add_run_options(s, coupling=False, fmi=True)
    s.add_argument("--out", default="loop.ssp", help="the .ssp file to write")
    s.set_defaults(func=cmd_export_ssp)

    c = subparsers.add_parser("export-container", formatter_class=fmt,
                              help="build one container FMU of the whole loop (fmu-manipulation-toolbox)")
    add_run_options(c, coupling=False)
    add_fmi_option(c, text="FMI version of the embedded FMUs: 2 (a container of the FMI 3.0 FMUs is not made; "
                           "export-ssp --fmi 3 exports the loop with them)")
    c.add_argument("--out", default="loop.fmu", help="the .fmu file to write (its stem is the model identifier)")
    c.add_argument("--mt", action="store_true", help="step the embedded FMUs in threads (same results)")
    c.set_defaults(func=cmd_export_container)

    e = subparsers.add_parser("env", formatter_class=fmt,
                              help="print the environment a native FMI host needs for the PythonFMU FMUs")
    e.add_argument("--format", choices=("sh", "plain"), default="sh",
                   help="sh: export lines for a POSIX shell (eval \"$(cable-cosim env)\"); plain: NAME=VALUE")
    e.add_argument("command", nargs=argparse.REMAINDER,
                   help="instead of printing, run this host command with the environment: "
                        "cable-cosim env -- ./my_host args...")
    e.set_defaults(func=cmd_env)
