"""``cable-cosim study``: a parameter sweep or Monte Carlo study of many runs on Dask."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .options import FMI_HELP, HelpFormatter, add_fmi_option, count
from .paths import CliError


def cmd_study(args: argparse.Namespace) -> int:
    from ..config import check_fmi_version
    from ..studies.study import run_study

    if args.fmi is not None:
        check_fmi_version(args.fmi)  # before the study file is read
    if args.resume and args.force:
        raise CliError("--resume and --force are not allowed together: --resume continues the study in --out, "
                       "--force replaces its results")

    def log(message: str) -> None:
        print(message, file=sys.stderr)

    try:
        df = run_study(args.study, out=args.out, resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                       fmu_dir=args.fmu_dir, progress=True, log=log, force=args.force, fmi_version=args.fmi)
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are in {Path(args.out) / 'runs.csv'}; --resume continues the study",
              file=sys.stderr)
        return 130
    bad = df[df["status"] != "ok"]
    print(f"study {args.study}: {len(df)} runs in {args.out} ({len(bad)} failed or diverged)")
    print(f"  runs    {Path(args.out) / 'runs.csv'}")
    print(f"  summary {Path(args.out) / 'SUMMARY.md'}")
    return 0


def register(subparsers: Any) -> None:
    """``cable-cosim study STUDY.toml --out DIR [--scheduler ADDR] [--workers N] [--resume | --force] [--fmi 3]``."""
    s = subparsers.add_parser("study", formatter_class=HelpFormatter,
                              help="run a parameter sweep or Monte Carlo study (TOML) on Dask")
    s.add_argument("study", help="study file (TOML; see studies/ and master.studies.spec)")
    s.add_argument("--out", default="results/study", help="results folder (runs.csv, study.json, SUMMARY.md)")
    s.add_argument("--scheduler", default=None, help="address of a Dask scheduler, e.g. tcp://head:8786 "
                                                     "(default: a local cluster)")
    s.add_argument("--workers", type=count, default=None, help="local worker processes (default: one per core)")
    s.add_argument("--resume", action="store_true", help="continue this study in --out: skip the runs already in "
                                                        "its runs.csv")
    s.add_argument("--force", action="store_true", help="replace the results --out holds (this study's or another's) "
                                                       "and start afresh")
    s.add_argument("--fmu-dir", default=None, help="folder of the FMUs (default: the study's fmu_dir or fmus)")
    add_fmi_option(s, default=None, text=f"{FMI_HELP} (default: the study's fmi, or 2)")
    s.set_defaults(func=cmd_study)
