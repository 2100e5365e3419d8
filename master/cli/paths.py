"""The checks of a command's paths before anything runs, and the error of an expected failure."""
from __future__ import annotations

import argparse
import tempfile
import zipfile
from pathlib import Path

from ..errors import ConfigError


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


def check_fmu_file(path: str) -> None:
    """Make sure ``path`` is an FMU archive; a bare model identifier gets the hint of its file in fmus/."""
    fmu = Path(path)
    if not fmu.exists():
        hint = ""
        if fmu.suffix != ".fmu" and "/" not in path and (Path("fmus") / f"{path}.fmu").is_file():
            hint = f"; did you mean fmus/{path}.fmu?"
        elif fmu.suffix != ".fmu" and "/" not in path:
            hint = f"; the FMUs are files such as fmus/{path}.fmu ('cable-cosim build' makes them)"
        raise CliError(f"{path}: no such file{hint}")
    if not fmu.is_file():
        raise CliError(f"{path} is not allowed: it is a folder; give an .fmu file")
    if not zipfile.is_zipfile(fmu):
        raise CliError(f"{path} is not allowed: it is not an FMU (not a zip archive)")


def check_result_file(path: str) -> None:
    """Make sure ``path`` is a run's data file (or sidecar) that exists."""
    p = Path(path)
    if not p.exists():
        raise CliError(f"{path}: no such file; give a run's data file, e.g. results/sine_pid_fontsm.csv")
    if not p.is_file() or p.suffix not in (".csv", ".parquet", ".json"):
        raise CliError(f"{path} is not allowed: give a run's data file (.csv or .parquet) or its sidecar (.json)")


def check_paths(args: argparse.Namespace) -> None:
    """Check every output path of the command (and the FMU of ``info``) before anything runs."""
    command = args.command
    if command in ("build", "run", "compare", "study", "tune"):
        check_folder(args.out, "--out")
    if command in ("run", "compare", "export-ssp", "export-container") or \
            (command in ("study", "tune") and args.fmu_dir):
        check_folder(args.fmu_dir, "--fmu-dir")
    if command in ("export-ssp", "export-container"):
        check_file_target(args.out, "--out")
    if command == "info":
        check_fmu_file(args.fmu)
    if command in ("plot", "animate"):
        check_result_file(args.result)
        if args.out:
            (check_folder if command == "plot" else check_file_target)(args.out, "--out")
