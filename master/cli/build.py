"""``cable-cosim build``: build every FMU into a folder."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from .options import FMU_DIR, HelpFormatter


def cmd_build(args: argparse.Namespace) -> int:
    from ..builder.fmus import build_all

    paths = build_all(args.out, force=args.force, log=lambda m: print(m, file=sys.stderr))
    print(f"{len(paths)} FMUs in {args.out}: {', '.join(p.name for p in paths.values())}")
    return 0


def register(subparsers: Any) -> None:
    b = subparsers.add_parser("build", formatter_class=HelpFormatter, help="build the FMUs (PythonFMU) into a folder")
    b.add_argument("--out", default=FMU_DIR, help="folder for the .fmu files")
    b.add_argument("--force", action="store_true", help="rebuild even if the FMUs are up to date")
    b.set_defaults(func=cmd_build)
