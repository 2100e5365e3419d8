"""Figures of a run and of the comparison: one style for all of them.

Every figure has one axis per quantity, its unit in the axis label, the
controllers told apart by colour and line style (:data:`STYLE`, Okabe-Ito
colours, safe for colour-blind readers), and the legend below the axes. A
time history is split into the initial transient (t <= 2 s,
:data:`master.metrics.STEADY_FROM`) and the steady phase, side by side, each
with its own y range. Figures are drawn with matplotlib's Agg backend;
pyplot is imported only when a figure is drawn.
"""
from __future__ import annotations

import os
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .controllers import CONTROLLERS
from .metrics import STEADY_FROM

DPI = 120
# controller -> (colour, line style, label); the proposed law is drawn on top of the others
STYLE: dict[str, tuple[str, Any, str]] = {
    "pid_fontsm": ("#000000", "-", CONTROLLERS["pid_fontsm"].label),
    "pid_nftsm": ("#D55E00", (0, (5, 1.5)), CONTROLLERS["pid_nftsm"].label),
    "pid1": ("#0072B2", (0, (6, 1.5, 1, 1.5)), CONTROLLERS["pid1"].label),
    "pid2": ("#009E73", (0, (1.5, 1)), CONTROLLERS["pid2"].label),
    "tde_smc": ("#56B4E9", (0, (8, 1.5, 1, 1.5, 1, 1.5)), CONTROLLERS["tde_smc"].label),
}
REFERENCE = {"color": "#999999", "lw": 3.0, "alpha": 0.7, "zorder": 1}
JOINT = {1: ("#0072B2", "-"), 2: ("#D55E00", (0, (5, 1.5)))}  # joint -> (colour, line style)


def line_kw(controller: str) -> dict[str, Any]:
    """Keyword arguments of ``Axes.plot`` for a controller's line."""
    colour, ls, label = STYLE[controller]
    on_top = controller == "pid_fontsm"
    return {"color": colour, "ls": ls, "label": label, "lw": 1.1 if on_top else 1.0, "zorder": 5 if on_top else 3}


def unit(text: str) -> str:
    """An FMI unit string as printed: ``rad/s2`` -> ``rad/s²``, ``N.m`` -> ``N·m``."""
    return text.replace("s2", "s²").replace("N.m", "N·m")


def output_unit(controller: str, name: str) -> str:
    """The unit of a controller output, from its law's ``OUTPUTS`` spec."""
    for base, _, u in CONTROLLERS[controller].law.OUTPUTS:
        if base == name:
            return unit(u)
    raise KeyError(f"{controller} has no output {name!r}")


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def phase_windows(t_end: float) -> list[tuple[float, float, str]]:
    """The time windows of a time-history figure: the transient and the steady phase, or the whole run."""
    if t_end > STEADY_FROM:
        return [(0.0, STEADY_FROM, f"initial transient, 0-{STEADY_FROM:g} s"),
                (STEADY_FROM, t_end, f"steady phase, t > {STEADY_FROM:g} s")]
    return [(0.0, t_end, "whole run")]


def phase_grid(plt, ylabels: Sequence[str], t_end: float, title: str, extra: Sequence[str] = (),
               row_height: float = 1.9, width: float = 10.0):
    """A figure with one row per quantity and one column per phase window (plus ``extra`` columns).

    Returns ``(fig, axes, windows)``, ``axes[row][column]``; the rows share each column's time axis.
    """
    windows = phase_windows(t_end)
    ratios = [1.0, 3.0][: len(windows)] + [1.3] * len(extra)
    rows, height = len(ylabels), 1.2 + row_height * len(ylabels)
    # a fixed layout, in inches (a layout engine would cost more than the drawing): the title's lines and the
    # column titles above, the y labels on the left, the x labels and the legend below
    top, bottom, left, right, row_gap, col_gap = 0.38 + 0.17 * (title.count("\n") + 1), 0.9, 0.95, 0.15, 0.14, 0.55
    axes_h = (height - top - bottom - row_gap * (rows - 1)) / rows
    axes_w = (width - left - right - col_gap * (len(ratios) - 1)) / len(ratios)
    fig = plt.figure(figsize=(width, height))
    axes = fig.subplots(rows, len(ratios), sharex="col", squeeze=False, gridspec_kw={
        "width_ratios": ratios, "left": left / width, "right": 1.0 - right / width, "top": 1.0 - top / height,
        "bottom": bottom / height, "hspace": row_gap / axes_h, "wspace": col_gap / axes_w})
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
    fig.suptitle(title, fontsize=10, y=1.0 - 0.08 / height, va="top")
    return fig, axes, windows


def plot_windows(row_axes, windows, t: np.ndarray, y: np.ndarray, **kw) -> None:
    """Plot y(t) in each window's axis, only the samples inside it (so each axis scales to its own window)."""
    for ax, (t0, t1, _) in zip(row_axes, windows):
        sel = (t >= t0) & (t <= t1)
        ax.plot(t[sel], y[sel], **kw)


def legend_below(fig, axes, ncol: int = 3) -> None:
    """One legend for the figure, below the axes, from the labelled lines of every axis (first label wins)."""
    seen: dict[str, Any] = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if seen:
        if fig.get_layout_engine() is None:  # a fixed layout (phase_grid) leaves room at the bottom
            fig.legend(list(seen.values()), list(seen), loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=ncol,
                       fontsize=8, frameon=False)
        else:
            fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=ncol, fontsize=8,
                       frameon=False)


def save(plt, fig, path: Path) -> Path:
    """Write the figure as PNG under a temporary name in the same folder, then rename it into place."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
    try:
        fig.savefig(tmp, dpi=DPI)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return path


def png_bytes(plt, fig) -> bytes:
    """The figure as PNG bytes, those :func:`save` writes."""
    import io

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=DPI)
    finally:
        plt.close(fig)
    return buf.getvalue()


def run_title(result) -> str:
    """The run figure's title: controller, reference, step, and whatever differs from the defaults."""
    cfg = result.resolved.config
    parts = [f"{result.resolved.entry.label}, {cfg.scenario} reference, h = {cfg.step * 1e3:g} ms"]
    if cfg.tde_delay_steps != 1:
        parts.append(f"L = {cfg.tde_delay_steps} steps")
    if cfg.coupling != "gauss-seidel":
        parts.append(f"{cfg.coupling} coupling")
    if result.status != "ok":
        parts.append(f"run {result.status} at t = {result.data[-1, 0]:g} s")
    title = ", ".join(parts)
    if cfg.overrides:
        title += "\n" + textwrap.fill("--set " + ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                                                          for k, v in cfg.overrides.items()), 110)
    return title


def plot_tracking_error(result, path: Path, title: str | None = None) -> None:
    """Write the run figure (:func:`tracking_figure`) as PNG."""
    plt = pyplot()
    save(plt, tracking_figure(plt, result, title), path)


def tracking_figure(plt, result, title: str | None = None):
    """The run figure: qd and q per joint, the tracking error e = qd - q, the motor torque tau.

    ``result`` needs only ``column(name)``; ``title`` defaults to :func:`run_title` of ``result``.
    """
    t = result.column("time")
    fig, axes, windows = phase_grid(
        plt, ["joint 1: q [rad]", "joint 2: q [rad]", "e = qd - q [rad]", "motor torque τ [N·m]"],
        float(t[-1]), run_title(result) if title is None else title, row_height=1.7)
    for i in (1, 2):
        colour, ls = JOINT[i]
        qd, q = result.column(f"reference.qd[{i}]"), result.column(f"plant.q[{i}]")
        plot_windows(axes[i - 1], windows, t, qd, label="reference qd", **REFERENCE)
        plot_windows(axes[i - 1], windows, t, q, color=colour, ls=ls, lw=1.0, zorder=3, label=f"joint {i}")
        with np.errstate(invalid="ignore"):  # a diverged run's inf - inf
            e = qd - q
        plot_windows(axes[2], windows, t, e, color=colour, ls=ls, lw=1.0, label=f"joint {i}")
        plot_windows(axes[3], windows, t, result.column(f"controller.tau[{i}]"), color=colour, ls=ls, lw=1.0,
                     label=f"joint {i}")
    legend_below(fig, axes)
    return fig
