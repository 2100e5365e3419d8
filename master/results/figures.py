"""Figures of a run and of the comparison: one style for all of them.

Every figure has one axis per quantity, its unit in the axis label, the
controllers told apart by colour and line style (:func:`styles`, Okabe-Ito
colours, safe for colour-blind readers), and the legend below the axes. A
time history is split into the initial transient (t <= 2 s,
:data:`master.results.metrics.STEADY_FROM`) and the steady phase, side by side, each
with its own y range. Figures are matplotlib Figures on the Agg canvas, made
without pyplot (:func:`new_figure`: no global figure registry, and a lighter
import); matplotlib is imported only when a figure is drawn.
"""
from __future__ import annotations

import functools
import os
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import RunSpec
from ..registry import controllers, get_controller
from .metrics import STEADY_FROM

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..cosim import RunResult

Windows = list[tuple[float, float, str]]  # (start, end, label) of each phase panel

DPI = 120
# zlib level of the PNGs: these line plots come out about 8 % larger than at Pillow's default of 6, in a tenth of
# the encoding time (the same pixels)
PNG_COMPRESSION = 1
# the line styles of the controllers in table order (Okabe-Ito colours); a controller whose ControllerSpec gives
# no style takes the next one
PALETTE: tuple[tuple[str, Any], ...] = (
    ("#000000", "-"), ("#D55E00", (0, (5, 1.5))), ("#0072B2", (0, (6, 1.5, 1, 1.5))), ("#009E73", (0, (1.5, 1))),
    ("#56B4E9", (0, (8, 1.5, 1, 1.5, 1, 1.5))), ("#E69F00", (0, (3, 1, 1, 1))), ("#CC79A7", (0, (4, 2))),
    ("#F0E442", (0, (1, 1, 4, 1))),
)


@functools.cache
def styles() -> dict[str, tuple[str, Any, str]]:
    """controller -> (colour, line style, label) for every registered controller."""
    out: dict[str, tuple[str, Any, str]] = {}
    free = iter(PALETTE * (1 + len(controllers()) // len(PALETTE)))
    for name, spec in controllers().items():
        colour, ls = spec.style if spec.style is not None else next(free)
        out[name] = (colour, ls, spec.label)
    return out


REFERENCE = {"color": "#999999", "lw": 3.0, "alpha": 0.7, "zorder": 1}
JOINT = {1: ("#0072B2", "-"), 2: ("#D55E00", (0, (5, 1.5)))}  # joint -> (colour, line style)


def line_kw(controller: str) -> dict[str, Any]:
    """Keyword arguments of ``Axes.plot`` for a controller's line."""
    colour, ls, label = styles()[controller]
    on_top = controller == next(iter(controllers()))  # the first in table order: the paper's proposed law
    return {"color": colour, "ls": ls, "label": label, "lw": 1.1 if on_top else 1.0, "zorder": 5 if on_top else 3}


def unit(text: str) -> str:
    """An FMI unit string as printed: ``rad/s2`` -> ``rad/s²``, ``N.m`` -> ``N·m``."""
    return text.replace("s2", "s²").replace("N.m", "N·m")


def output_unit(controller: str, name: str) -> str:
    """The unit of a controller output, from its law's ``OUTPUTS`` spec."""
    for base, _, u in get_controller(controller).law.OUTPUTS:
        if base == name:
            return unit(u)
    raise KeyError(f"{controller} has no output {name!r}")


def import_matplotlib() -> None:
    """Import what :func:`new_figure` needs (ahead of the first figure, e.g. in a thread)."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401


def new_figure(**kw: Any) -> Any:
    """A matplotlib ``Figure(**kw)`` on the Agg canvas; it needs no closing (nothing but its owner refers to it)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def phase_windows(t_end: float) -> list[tuple[float, float, str]]:
    """The time windows of a time-history figure: the transient and the steady phase, or the whole run."""
    if t_end > STEADY_FROM:
        return [(0.0, STEADY_FROM, f"initial transient, 0-{STEADY_FROM:g} s"),
                (STEADY_FROM, t_end, f"steady phase, t > {STEADY_FROM:g} s")]
    return [(0.0, t_end, "whole run")]


def fixed_grid(rows: int, cols: int, width: float, height: float, title: str, *,
               width_ratios: Sequence[float] | None = None, col_gap: float = 0.55, bottom: float = 0.9,
               left: float = 0.95, sharex: bool | str = "col") -> tuple[Figure, Any]:
    """A figure of ``rows`` x ``cols`` axes (``axes[row][column]``) laid out with fixed margins [in].

    A layout engine would cost more than the drawing. The margins leave room for the title's lines
    and column titles above, the y labels on the left (``left``; ``col_gap`` between columns, wider
    when every column has its own y label) and the x labels and a legend below (``bottom``).
    """
    top, right, row_gap = 0.38 + 0.17 * (title.count("\n") + 1), 0.15, 0.14
    axes_h = (height - top - bottom - row_gap * (rows - 1)) / rows
    axes_w = (width - left - right - col_gap * (cols - 1)) / cols
    fig = new_figure(figsize=(width, height))
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False, gridspec_kw={
        "width_ratios": width_ratios, "left": left / width, "right": 1.0 - right / width, "top": 1.0 - top / height,
        "bottom": bottom / height, "hspace": row_gap / axes_h, "wspace": col_gap / axes_w})
    return fig, axes


def phase_grid(ylabels: Sequence[str], t_end: float, title: str, extra: Sequence[str] = (),
               row_height: float = 1.9, width: float = 10.0) -> tuple[Figure, Any, Windows]:
    """A figure with one row per quantity and one column per phase window (plus ``extra`` columns).

    Returns ``(fig, axes, windows)``, ``axes[row][column]``; the rows share each column's time axis.
    """
    windows = phase_windows(t_end)
    ratios = [1.0, 3.0][: len(windows)] + [1.3] * len(extra)
    fig, axes = fixed_grid(len(ylabels), len(ratios), width, 1.2 + row_height * len(ylabels), title,
                           width_ratios=ratios)
    for col, head in enumerate([w[2] for w in windows] + list(extra)):
        axes[0][col].set_title(head, fontsize=9)
        axes[-1][col].set_xlabel("time t [s]")
    for col, (t0, t1, _) in enumerate(windows):
        axes[0][col].set_xlim(t0, t1)
    for row, label in enumerate(ylabels):
        axes[row][0].set_ylabel(label)
        for ax in axes[row]:
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
    grid_title(fig, title)
    return fig, axes, windows


def grid_title(fig: Figure, title: str) -> None:
    """Set the title of a :func:`fixed_grid` figure (its room is laid out for the title's number of lines)."""
    fig.suptitle(title, fontsize=10, y=1.0 - 0.08 / fig.get_figheight(), va="top")


def plot_windows(row_axes: Sequence[Axes], windows: Windows, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    """Plot y(t) in each window's axis, only the samples inside it (so each axis scales to its own window)."""
    for ax, (t0, t1, _) in zip(row_axes, windows):
        sel = (t >= t0) & (t <= t1)
        ax.plot(t[sel], y[sel], **kw)


def window_lines(row_axes: Sequence[Axes], windows: Windows, **kw: Any) -> list[Any]:
    """An empty line in each window's axis, for :func:`set_window_data`."""
    return [ax.plot([], [], **kw)[0] for ax, _ in zip(row_axes, windows)]


def set_window_data(lines: Sequence[Any], windows: Windows, t: np.ndarray, y: np.ndarray) -> None:
    """Give each window's line the samples of y(t) inside its window, as :func:`plot_windows` plots them."""
    for line, (t0, t1, _) in zip(lines, windows):
        sel = (t >= t0) & (t <= t1)
        line.set_data(t[sel], y[sel])


def legend_below(fig: Figure, axes: Any, ncol: int = 3) -> None:
    """One legend for the figure, in the room :func:`fixed_grid` leaves below the axes, from the labelled lines
    of every axis (first label wins)."""
    seen: dict[str, Any] = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=ncol,
                   fontsize=8, frameon=False)


def save(fig: Figure, path: Path, dpi: float = DPI) -> Path:
    """Write the figure as PNG (:func:`png_bytes`) under a temporary name in the same folder, then rename it
    into place."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
    try:
        tmp.write_bytes(png_bytes(fig, dpi))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def png_bytes(fig: Figure, dpi: float = DPI) -> bytes:
    """The figure as PNG bytes at ``dpi``."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESSION})
    return buf.getvalue()


def run_title(result: RunResult) -> str:
    """The run figure's title: controller, reference, step, and whatever differs from the defaults."""
    return config_title(result.spec, result.status, float(result.data[-1, 0]) if len(result.data) else 0.0)


def config_title(cfg: RunSpec, status: str = "ok", t_last: float = 0.0) -> str:
    """The run figure's title for the run ``cfg``, which ended ``status`` at ``t_last`` [s]."""
    parts = [f"{cfg.controller_spec.label}, {cfg.scenario} reference, h = {cfg.step * 1e3:g} ms"]
    if cfg.tde_delay_steps != 1:
        parts.append(f"L = {cfg.tde_delay_steps} steps")
    if cfg.coupling != "gauss-seidel":
        parts.append(f"{cfg.coupling} coupling")
    if status != "ok":
        parts.append(f"run {status} at t = {t_last:g} s")
    title = ", ".join(parts)
    if cfg.overrides:
        title += "\n" + textwrap.fill("--set " + ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                                                          for k, v in cfg.overrides.items()), 110)
    return title


def plot_tracking_error(result: Any, path: Path, title: str | None = None) -> None:
    """Write the run figure (:func:`tracking_figure`) as PNG."""
    save(tracking_figure(result, title), path)


def tracking_figure(result: Any, title: str | None = None) -> Figure:
    """The run figure: qd and q per joint, the tracking error e = qd - q, the motor torque tau.

    ``result`` needs only ``column(name)``; ``title`` defaults to :func:`run_title` of ``result``.
    """
    title = run_title(result) if title is None else title
    return TrackingFigure(float(result.column("time")[-1]), title).fill(result, title)


class TrackingFigure:
    """The run figure of :func:`tracking_figure`, laid out before its data are known.

    ``TrackingFigure(t_end, title)`` makes the axes, labels, legend and empty lines of
    the figure of a run whose last row is at ``t_end`` [s]; :meth:`fits` tells whether a
    run's last time and title fit that layout, :meth:`fill` puts the run's columns into it.
    The output process (:class:`master.results.output.OutputProcess`) makes it while the loop runs.
    """

    ROWS = ("joint 1: q [rad]", "joint 2: q [rad]", "e = qd - q [rad]", "motor torque τ [N·m]")

    def __init__(self, t_end: float, title: str) -> None:
        self.fig, self.axes, self.windows = phase_grid(self.ROWS, t_end, title, row_height=1.7)
        self.title_lines = title.count("\n")
        self.lines: dict[tuple[str, int], list[Any]] = {}
        for i in (1, 2):
            colour, ls = JOINT[i]
            joint = {"color": colour, "ls": ls, "lw": 1.0}
            self.lines[("qd", i)] = window_lines(self.axes[i - 1], self.windows, label="reference qd", **REFERENCE)
            self.lines[("q", i)] = window_lines(self.axes[i - 1], self.windows, zorder=3, label=f"joint {i}", **joint)
            self.lines[("e", i)] = window_lines(self.axes[2], self.windows, label=f"joint {i}", **joint)
            self.lines[("tau", i)] = window_lines(self.axes[3], self.windows, label=f"joint {i}", **joint)
        legend_below(self.fig, self.axes)

    def fits(self, t_end: float, title: str) -> bool:
        """Whether a run whose last row is at ``t_end`` [s], titled ``title``, has this figure's layout."""
        return phase_windows(t_end) == self.windows and title.count("\n") == self.title_lines

    def fill(self, result: Any, title: str) -> Figure:
        """Put the columns of ``result`` (``column(name)``) into the lines, scale the axes, set the title."""
        t = result.column("time")
        for i in (1, 2):
            qd, q = result.column(f"reference.qd[{i}]"), result.column(f"plant.q[{i}]")
            with np.errstate(invalid="ignore"):  # a diverged run's inf - inf
                e = qd - q
            for name, y in (("qd", qd), ("q", q), ("e", e), ("tau", result.column(f"controller.tau[{i}]"))):
                set_window_data(self.lines[(name, i)], self.windows, t, y)
        for ax in np.ravel(self.axes):
            ax.relim()
            ax.autoscale_view()
        grid_title(self.fig, title)
        return self.fig
