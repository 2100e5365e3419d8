"""The 2-DOF arm of a run, animated from its data file: ``cable-cosim animate``.

The kinematics are those of the plant of section 4.1 (point masses at the link ends, eqs. 29-31):
q1 is link 1's angle from the horizontal x axis, q2 link 2's angle from link 1, both counter-clockwise,
and gravity acts along -y, for the gravity torque G(q) of eq. (31) is the gradient of the potential
V(q) = (m1 + m2) g l1 sin(q1) + m2 g l2 sin(q1 + q2) of the joints' heights (:func:`arm_points`).

Each frame draws the arm at q (links l1, l2 from the sidecar's plant parameters), the reference pose qd
as a ghost, the path of the end effector so far, and the time and tracking error e = qd - q as text.
Frames are taken at ``fps`` frames per second of the animation, ``speed`` seconds of simulated time per
second (each frame shows the last row at or before its time), drawn on a matplotlib Figure on the Agg
canvas (no pyplot) and written by matplotlib's PillowWriter (GIF) or, where ffmpeg is on PATH, its
FFMpegWriter (MP4).
"""
from __future__ import annotations

import functools
import math
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError

#: the columns an animation draws
ARM_COLUMNS = ("time", "plant.q[1]", "plant.q[2]", "reference.qd[1]", "reference.qd[2]")
SUFFIXES = (".gif", ".mp4")
ARM = {"color": "#0072B2", "lw": 4.0, "solid_capstyle": "round", "marker": "o", "ms": 7, "mfc": "white",
       "mew": 1.5, "zorder": 4}
GHOST = {"color": "#BBBBBB", "lw": 11.0, "alpha": 0.6, "solid_capstyle": "round", "marker": "o", "ms": 12,
         "mfc": "#BBBBBB", "mec": "#BBBBBB", "zorder": 3}
TRACE = {"color": "#D55E00", "lw": 1.0, "alpha": 0.9, "zorder": 2}


def arm_points(q1: np.ndarray | float, q2: np.ndarray | float, l1: float, l2: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The elbow (x1, y1) and the end effector (x2, y2) [m] of joint angles q1, q2 [rad] (module docstring)."""
    q1, q2 = np.asarray(q1, dtype=float), np.asarray(q2, dtype=float)
    x1, y1 = l1 * np.cos(q1), l1 * np.sin(q1)
    return x1, y1, x1 + l2 * np.cos(q1 + q2), y1 + l2 * np.sin(q1 + q2)


def frame_rows(time: np.ndarray, speed: float, fps: int) -> np.ndarray:
    """The row shown by each frame: frame i at simulated time i speed / fps (the last frame at the end of the
    run), the last row at or before it."""
    t_end = float(time[-1]) - float(time[0])
    n = int(math.floor(t_end * fps / speed + 1e-9)) + 1
    at = float(time[0]) + np.arange(n) * (speed / fps)
    if at[-1] < time[-1]:
        at = np.append(at, time[-1])
    return np.clip(np.searchsorted(time, at * (1 + 1e-12), side="right") - 1, 0, len(time) - 1)


def check_target(out: Path) -> None:
    """ConfigError for an ``--out`` the animation cannot be written to: another suffix, MP4 without ffmpeg."""
    if out.suffix.lower() not in SUFFIXES:
        raise ConfigError(f"--out {out} is not allowed: give a .gif or an .mp4 file")
    if out.suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        raise ConfigError(f"--out {out} needs ffmpeg, which is not on PATH: install ffmpeg, or write a GIF "
                          f"(--out {out.with_suffix('.gif')})")


class ArmFigure:
    """The figure of the animation: the arm, its ghost, the end-effector path and the texts.

    The static parts are drawn once (:meth:`prepare`); each frame restores them and draws the moving
    parts over them (:meth:`draw`), on the Agg canvas whose pixels the writers take.
    """

    def __init__(self, l1: float, l2: float, title: str, size: float = 5.0, dpi: float = 80.0) -> None:
        from .figures import new_figure

        reach = 1.08 * (l1 + l2)
        self.fig = new_figure(figsize=(size, size), dpi=dpi)
        ax = self.fig.add_axes((0.13, 0.11, 0.82, 0.76))
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.tick_params(labelsize=8)
        ax.plot([0.0], [0.0], marker="s", color="0.2", ms=9, zorder=5)
        ax.annotate("", xy=(0.86 * reach, 0.62 * reach), xytext=(0.86 * reach, 0.92 * reach),
                    arrowprops={"arrowstyle": "->", "color": "0.4"})
        ax.text(0.9 * reach, 0.77 * reach, "g", color="0.4", fontsize=9)
        self.trace = ax.plot([], [], label="end-effector path", animated=True, **TRACE)[0]
        self.ghost = ax.plot([], [], label="reference pose qd", animated=True, **GHOST)[0]
        self.arm = ax.plot([], [], label="arm at q", animated=True, **ARM)[0]
        self.clock = ax.text(0.03, 0.96, "", transform=ax.transAxes, va="top", fontsize=9, family="monospace",
                             animated=True)
        self.fig.suptitle(title, fontsize=9, y=0.985, va="top")
        self.fig.text(0.5, 0.905, "q1 from the horizontal, q2 from link 1, counter-clockwise; gravity along -y",
                      ha="center", fontsize=7, color="0.35")
        ax.legend(loc="lower left", fontsize=7, frameon=False)
        self.l1, self.l2 = l1, l2
        self._background: Any = None

    @property
    def size(self) -> tuple[int, int]:
        """The frame's width and height [pixels]."""
        w, h = self.fig.canvas.get_width_height()
        return int(w), int(h)

    def prepare(self) -> None:
        """Draw the static parts once and keep their pixels."""
        canvas = self.fig.canvas
        canvas.draw()
        self._background = canvas.copy_from_bbox(self.fig.bbox)

    def draw(self, q: tuple[float, float], qd: tuple[float, float], path: tuple[np.ndarray, np.ndarray],
             t: float) -> np.ndarray:
        """One frame: the arm at ``q``, the ghost at ``qd``, the ``path`` (x, y) so far, at time ``t`` [s]; returns
        the canvas's RGBA pixels (height x width x 4, a view)."""
        if self._background is None:
            self.prepare()
        x1, y1, x2, y2 = arm_points(q[0], q[1], self.l1, self.l2)
        self.arm.set_data([0.0, float(x1), float(x2)], [0.0, float(y1), float(y2)])
        gx1, gy1, gx2, gy2 = arm_points(qd[0], qd[1], self.l1, self.l2)
        self.ghost.set_data([0.0, float(gx1), float(gx2)], [0.0, float(gy1), float(gy2)])
        self.trace.set_data(*path)
        e1, e2 = qd[0] - q[0], qd[1] - q[1]
        self.clock.set_text(f"t = {t:7.3f} s\ne1 = {e1:+.2e} rad\ne2 = {e2:+.2e} rad")
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for artist in (self.trace, self.ghost, self.arm, self.clock):
            self.fig.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())


TRACE_POINTS = 2000  # at most this many points of the end-effector path are drawn (and the current one)


def animate(table: Any, meta: dict[str, Any], out: Path | str, speed: float = 1.0, fps: int = 20,
            dpi: float = 80.0, progress: bool | None = None,
            log: Callable[[str], None] | None = None) -> tuple[Path, int]:
    """Write the animation of a run (its data ``table``, a DataFrame with :data:`ARM_COLUMNS`, and its sidecar
    ``meta``) into ``out`` (.gif, or .mp4 with ffmpeg); return the path and the number of frames.

    ``progress``: a tqdm bar on stderr (None: when stderr is a terminal).
    """
    from tqdm import tqdm

    from ..config import RunSpec
    from .figures import config_title

    out = Path(out)
    check_target(out)
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed {speed!r} is not allowed: must be a number > 0 (simulated seconds per second)")
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 100:
        raise ConfigError(f"--fps {fps!r} is not allowed: must be a whole number of frames per second, 1 to 100")
    missing = [c for c in ARM_COLUMNS if c not in table.columns]
    if missing:
        raise ConfigError(f"the data file has no column {missing[0]}: the animation draws {', '.join(ARM_COLUMNS)}")
    plant = meta["parameters"]["plant"]
    spec = RunSpec(**meta["config"])
    t = table["time"].to_numpy(dtype=float)
    q = table[["plant.q[1]", "plant.q[2]"]].to_numpy(dtype=float)
    qd = table[["reference.qd[1]", "reference.qd[2]"]].to_numpy(dtype=float)
    _, _, x2, y2 = arm_points(q[:, 0], q[:, 1], plant["l1"], plant["l2"])
    traced = np.arange(0, len(t), max(1, -(-len(t) // TRACE_POINTS)))
    rows = frame_rows(t, speed, fps)
    title = config_title(spec, meta["status"], meta["time_reached_s"]).replace("\n", " ")
    title = title if len(title) <= 80 else title[:77] + "..."
    figure = ArmFigure(plant["l1"], plant["l2"], f"{title}\nspeed {speed:g}x", dpi=dpi)

    def frame(k: int) -> np.ndarray:
        path = traced[: np.searchsorted(traced, k, side="right")]
        return figure.draw((q[k, 0], q[k, 1]), (qd[k, 0], qd[k, 1]), (np.append(x2[path], x2[k]),
                                                                       np.append(y2[path], y2[k])), t[k])

    gif = out.suffix.lower() == ".gif"
    writer = _writers()[0 if gif else 1](fps=fps)
    if gif:  # one palette for every frame, from the last one, which holds every colour (the whole path)
        writer.palette_of(frame(int(rows[-1])))
    if log:
        log(f"drawing {len(rows)} frames of the arm ({t[-1] - t[0]:g} s at {speed:g}x, {fps:g} frames/s) into {out}")
    show = sys.stderr.isatty() if progress is None else progress
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    try:
        with writer.saving(figure.fig, str(tmp), dpi), \
                tqdm(rows, unit="frame", file=sys.stderr, disable=not show, leave=False) as bar:
            for k in bar:
                writer.put(frame(int(k)))
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out, len(rows)


@functools.cache
def _writers() -> tuple[type, type]:
    """matplotlib's PillowWriter (GIF) and FFMpegWriter (MP4), given each frame as the canvas's pixels
    (:meth:`ArmFigure.draw`) by ``put`` rather than drawing the whole figure again."""
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from PIL import Image

    class GifWriter(PillowWriter):
        """Each frame mapped to one 64-colour palette as it comes (one byte a pixel in memory)."""

        palette: Any = None

        def palette_of(self, rgba: np.ndarray) -> None:
            image = Image.fromarray(rgba, "RGBA").convert("RGB")
            self.palette = image.quantize(colors=64, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)

        def put(self, rgba: np.ndarray) -> None:
            image = Image.fromarray(rgba, "RGBA").convert("RGB")
            self._frames.append(image.quantize(palette=self.palette, dither=Image.Dither.NONE))  # type: ignore[attr-defined]

    class Mp4Writer(FFMpegWriter):
        """The frames' RGBA pixels piped to ffmpeg."""

        def __init__(self, fps: int) -> None:
            super().__init__(fps=fps)
            self.frame_format = "rgba"

        def put(self, rgba: np.ndarray) -> None:
            self._proc.stdin.write(rgba.tobytes())  # type: ignore[attr-defined]

    return GifWriter, Mp4Writer
