"""``cable-cosim build``: build every FMU into a folder, as FMI 2.0 and/or FMI 3.0 co-simulation FMUs."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from .options import FMU_DIR, HelpFormatter

#: --fmi: the FMI versions each choice builds
FMI_CHOICES = {"2": (2,), "3": (3,), "all": (2, 3)}


def cmd_build(args: argparse.Namespace) -> int:
    from ..builder.fmus import build_all
    from ..builder.layout import fmu_folder

    for version in FMI_CHOICES[args.fmi]:
        folder = fmu_folder(args.out, version)
        paths = build_all(folder, force=args.force, log=lambda m: print(m, file=sys.stderr), fmi_version=version)
        print(f"{len(paths)} FMI {version}.0 FMUs in {folder}: {', '.join(p.name for p in paths.values())}")
    return 0


def register(subparsers: Any) -> None:
    b = subparsers.add_parser("build", formatter_class=HelpFormatter,
                              help="build the FMUs (PythonFMU: FMI 2.0, PythonFMU3: FMI 3.0) into a folder")
    b.add_argument("--out", default=FMU_DIR, help="folder for the .fmu files (FMI 3.0: its subfolder fmi3)")
    b.add_argument("--fmi", choices=list(FMI_CHOICES), default="2",
                   help="FMI version: 2 (PythonFMU), 3 (PythonFMU3, into OUT/fmi3) or all (both)")
    b.add_argument("--force", action="store_true", help="rebuild even if the FMUs are up to date")
    b.set_defaults(func=cmd_build)
