"""``cable-cosim tune``: every law of a tuning file tuned by Optuna with the same budget, its trials on Dask."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .options import HelpFormatter, count


def cmd_tune(args: argparse.Namespace) -> int:
    from ..studies.tune import run_tune

    def log(message: str) -> None:
        print(message, file=sys.stderr)

    out = Path(args.out)
    try:
        df = run_tune(args.tune, out=out, resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                      fmu_dir=args.fmu_dir, seed=args.seed, progress=True, log=log)
    except KeyboardInterrupt:
        print(f"interrupted: the finished trials are in {out / 'trials.csv'}; --resume continues the tune",
              file=sys.stderr)
        return 130
    tuned = df[df["search"] != "table1"]
    print(f"tune {args.tune}: {len(tuned)} trials in {out} ({int(tuned['feasible'].sum())} feasible)")
    for name in ("trials.csv", "pareto.csv", "validation.csv", "REPORT.md"):
        if (out / name).exists():
            print(f"  {name:14s} {out / name}")
    return 0


def register(subparsers: Any) -> None:
    """``cable-cosim tune TUNE.toml --out DIR [--scheduler ADDR] [--workers N] [--resume] [--fmu-dir DIR]``."""
    s = subparsers.add_parser("tune", formatter_class=HelpFormatter,
                              help="tune every law of a tuning file (TOML) with the same budget: Pareto fronts of "
                                   "accuracy against torque, checked on validation scenarios and plants")
    s.add_argument("tune", help="tuning file (TOML; see studies/tune_small.toml and master.studies.tune_file)")
    s.add_argument("--out", default="results/tune", help="results folder (trials.csv, pareto.csv, validation.csv, "
                   "tune.json, REPORT.md, the Optuna journal)")
    s.add_argument("--scheduler", default=None, help="address of a Dask scheduler, e.g. tcp://head:8786 "
                                                     "(default: a local cluster)")
    s.add_argument("--workers", type=count, default=None, help="local worker processes (default: one per core)")
    s.add_argument("--resume", action="store_true", help="continue the tune in --out (after a crash, a kill or "
                   "Ctrl-C, or with a larger trials budget)")
    s.add_argument("--seed", type=int, default=None, help="use this seed for every search instead of the file's")
    s.add_argument("--fmu-dir", default=None, help="folder of the FMUs (default: the file's fmu_dir or fmus)")
    s.set_defaults(func=cmd_tune)
