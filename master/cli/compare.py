"""``cable-cosim compare``: the paper's comparison (section 4) on a local Dask cluster."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..config import COUPLINGS
from .options import DEFAULTS, FMU_DIR, HelpFormatter, add_fmi_option, add_output_options, count, selection_from_args


def cmd_compare(args: argparse.Namespace) -> int:
    from ..studies.compare import compare

    selection = selection_from_args(args)
    summary = compare(out_dir=args.out, stop_time=args.stop_time, step=args.step,
                      tde_delay_steps=args.tde_delay_steps, coupling=args.coupling, fmu_dir=args.fmu_dir,
                      jobs=args.jobs, figures=not args.no_plot, log=lambda m: print(m, file=sys.stderr),
                      force=args.force, output=selection, fmi_version=args.fmi)
    failed = [r for r in summary["results"] if r["status"] != "ok"]
    print(f"comparison of {len(summary['results'])} runs written to {args.out} in {summary['wall_s']:.1f} s "
          f"({summary['jobs']} processes)")
    print(f"  report  {summary['report']}")
    print(f"  metrics {Path(args.out) / 'metrics.csv'} and metrics.md; {len(summary['figures'])} figures"
          + ("" if args.no_plot or selection.is_default else " (drawn from the full-rate runs)"))
    for r in failed:
        print(f"error: {r['scenario']} {r['controller']}: {r['status']}: {r['message']}", file=sys.stderr)
    return 2 if failed else 0


def register(subparsers: Any) -> None:
    c = subparsers.add_parser("compare", formatter_class=HelpFormatter,
                              help="run the five controllers on both references (section 4): CSVs, metrics, figures, "
                                   "report")
    c.add_argument("--stop-time", type=float, default=DEFAULTS.stop_time, help="simulated time per run [s]")
    c.add_argument("--step", type=float, default=DEFAULTS.step, help="communication step h [s]")
    c.add_argument("--tde-delay-steps", type=int, default=DEFAULTS.tde_delay_steps, help="TDE delay L in steps")
    c.add_argument("--coupling", default=DEFAULTS.coupling, choices=COUPLINGS, help="coupling order")
    c.add_argument("--out", default="results/compare", help="output folder")
    c.add_argument("--fmu-dir", default=FMU_DIR, help="folder of the FMUs (built there if missing/stale)")
    add_fmi_option(c)
    c.add_argument("--jobs", type=count, default=None, help="parallel processes (default: one per core)")
    c.add_argument("--no-plot", action="store_true", help="skip the figures")
    c.add_argument("--force", action="store_true",
                   help="replace the results of another comparison in --out (without it such a folder is refused)")
    add_output_options(c, "each run's data file")
    c.set_defaults(func=cmd_compare)
