"""``cable-cosim animate``: the 2-DOF arm of a run drawn from its data file, as a GIF or MP4."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from .options import HelpFormatter


def cmd_animate(args: argparse.Namespace) -> int:
    from ..results.animation import ARM_COLUMNS, animate, check_target
    from ..results.files import read_result

    path = Path(args.result)
    out = Path(args.out) if args.out else path.with_name(f"{path.stem}_arm.gif")
    check_target(out)
    table, meta = read_result(path, ARM_COLUMNS)
    t0 = time.perf_counter()
    written, frames = animate(table, meta, out, speed=args.speed, fps=args.fps, progress=None,
                              log=lambda m: print(m, file=sys.stderr))
    print(f"wrote {written}: {frames} frames at {args.fps} frames/s, {args.speed:g}x, drawn in "
          f"{time.perf_counter() - t0:.1f} s")
    return 0


def register(subparsers: Any) -> None:
    a = subparsers.add_parser("animate", formatter_class=HelpFormatter,
                              help="animate the arm of a run (q, the reference pose, the end-effector path) as GIF/MP4")
    a.add_argument("result", help="a run's data file (STEM.csv or STEM.parquet) with its sidecar STEM.json beside it")
    a.add_argument("--out", default=None,
                   help="the .gif (Pillow) or .mp4 (needs ffmpeg on PATH) to write (default: STEM_arm.gif beside "
                        "the data file)")
    a.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of animation")
    a.add_argument("--fps", type=int, default=20, help="frames per second of the animation (a GIF shows 10, 20, 25 "
                                                      "or 50 exactly)")
    a.set_defaults(func=cmd_animate)
