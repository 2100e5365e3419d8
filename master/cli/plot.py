"""``cable-cosim plot``: a run's figure drawn again from its data file and sidecar."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .options import HelpFormatter


def cmd_plot(args: argparse.Namespace) -> int:
    from ..results.figures import plot_tracking_error
    from ..results.files import FIGURE_COLUMNS, FigureRows, read_result, run_title_of

    path = Path(args.result)
    table, meta = read_result(path, FIGURE_COLUMNS)
    rows = FigureRows(list(FIGURE_COLUMNS), len(table))  # as the run drew it: every row up to 40 000, else peaks
    data = table.to_numpy(dtype=float)
    for k0 in range(0, len(data), 10_000):
        rows.add(data[k0:k0 + 10_000])
    out = Path(args.out) if args.out else path.parent
    out.mkdir(parents=True, exist_ok=True)
    png = out / f"{path.stem}_tracking_error.png"
    plot_tracking_error(rows.table(), png, run_title_of(meta))
    print(f"wrote {png}: {len(table)} rows of {path.name}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("plot", formatter_class=HelpFormatter,
                              help="draw a run's figure again from its CSV or Parquet file and sidecar")
    p.add_argument("result", help="a run's data file (STEM.csv or STEM.parquet) with its sidecar STEM.json beside it")
    p.add_argument("--out", default=None, help="folder of STEM_tracking_error.png (default: the data file's folder)")
    p.set_defaults(func=cmd_plot)
