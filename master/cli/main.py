"""The command line of cable-cosim: ``cable-cosim COMMAND ...``, one module per command in :mod:`master.cli`.

Every expected failure is one line on stderr (``error: ...``) and exit status 2; SIGINT ends with 130.
"""
from __future__ import annotations

import argparse
import difflib
import os
import sys
from typing import TYPE_CHECKING

from ..errors import ConfigError, DependencyError
from .paths import check_paths

if TYPE_CHECKING:
    from ..results.output import OutputProcess

DESCRIPTION = ("Co-simulation of the adaptive PID-FONTSM control with time-delay estimation for a cable-driven "
               "2-DOF manipulator: plant and controllers as FMI 2.0 co-simulation FMUs, coupled by an fmpy master.")


def version() -> str:
    """The installed cable-cosim's version."""
    from importlib import metadata

    try:
        return metadata.version("cable-cosim")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def make_parser() -> argparse.ArgumentParser:
    from . import animate, build, compare, export, info, plot, run, study, tune
    from .options import HelpFormatter, Parser

    p = Parser(prog="cable-cosim", formatter_class=HelpFormatter, description=DESCRIPTION)
    p.add_argument("-V", "--version", action="version", version=f"cable-cosim {version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (build, run, compare, study, tune, plot, animate, info, export):
        module.register(sub)
    return p


def commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The parser of each command, by name."""
    return next(a for a in parser._subparsers._group_actions  # type: ignore[union-attr]
                if isinstance(a, argparse._SubParsersAction)).choices


def unknown_command(parser: argparse.ArgumentParser, argv: list[str]) -> str | None:
    """The error line for a first argument that is no command (with the nearest one), or None."""
    if not argv or argv[0].startswith("-"):
        return None
    if argv[0] in commands(parser):
        return None
    names = list(commands(parser))
    near = difflib.get_close_matches(argv[0], names, n=1)
    return (f"error: {argv[0]!r} is not a command: " + (f"did you mean {near[0]}? " if near else "")
            + f"choose one of {', '.join(names)}")


def main(argv: list[str] | None = None, output: OutputProcess | None = None) -> int:
    """Run the command of ``argv``; ``output``: the output process forked for a ``run`` (else it forks one),
    which the caller closes."""
    parser = make_parser()
    argv = sys.argv[1:] if argv is None else argv
    if (problem := unknown_command(parser, argv)) is not None:
        print(problem, file=sys.stderr)
        return 2
    args, extra = parser.parse_known_args(argv)
    if extra:  # the command's parser names itself in the error line
        commands(parser)[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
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

