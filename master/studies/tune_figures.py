"""The figures of a tune's report, in the controllers' styles of :func:`master.results.figures.styles`.

- ``fronts.png`` (``fronts_2.png``, ... for the other objective sets): every law's feasible trials (small
  dots) and its Pareto front (a step line), accuracy on a log axis against effort, the Table 1 point
  of each law a star;
- ``hypervolume.png``: the normalised hypervolume of front 1 against the number of trials of each
  search (one line per law and search; seeds of one search share its line style);
- ``validation.png``: each validated trial's accuracy in validation against training (log-log), one
  panel per validation set, the diagonal marking no gap.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..results.figures import legend_below, new_figure, save, styles
from .tune_fronts import (
    front,
    points,
    scale,
    table1,
    tuned,
    usable,
    validated,
    validation_of,
    volume_curve,
)
from .tune_spec import TABLE1, Objective, TuneSpec

LINE_STYLES = ("-", "--", ":", "-.")  # one per search, in the hypervolume figure


def _axis(o: Objective) -> str:
    from ..results.figures import unit
    from ..results.metrics import metric_unit

    return f"{o.label} [{unit(metric_unit(o.metric))}]"


def write_figures(tune: TuneSpec, trials: Any, validation: Any, out_dir: Path) -> list[Path]:
    """Write the figures of the report into ``out_dir``; return their paths (a figure with nothing to draw is
    left out)."""
    paths = []
    for k, objectives in enumerate(tune.fronts()):
        if len(objectives) >= 2:
            name = "fronts.png" if k == 0 else f"fronts_{k + 1}.png"
            path = fronts_figure(tune, trials, objectives, out_dir / name)
            if path is not None:
                paths.append(path)
    for maker in (hypervolume_figure, validation_figure):
        path = maker(tune, trials, validation, out_dir)
        if path is not None:
            paths.append(path)
    return paths


def fronts_figure(tune: TuneSpec, trials: Any, objectives: Sequence[Objective], path: Path) -> Path | None:
    acc, effort = objectives[0], objectives[1]
    fig = new_figure(figsize=(7.5, 5.4))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.12, right=0.97, top=0.91, bottom=0.24)
    drawn = False
    star = "Table 1's gains (in the law's colour)"
    for c in tune.controllers:
        colour, _, label = styles()[c]
        df = tuned(trials)
        df = df[df["controller"] == c]
        ok = usable(df, objectives)
        pts = points(df, objectives)[ok]
        positive = pts[:, 0] > 0
        ax.scatter(pts[positive, 1], pts[positive, 0], s=5, color=colour, alpha=0.25, linewidths=0)
        f = points(front(trials, c, objectives), objectives)
        f = f[f[:, 0] > 0]
        if len(f):
            order = np.argsort(f[:, 1])
            ax.step(f[order, 1], f[order, 0], where="post", color=colour, lw=1.2, marker="o", ms=3, label=label)
            drawn = True
        t1 = table1(trials, c)
        if t1 is not None and np.isfinite([t1[acc.label], t1[effort.label]]).all() and t1[acc.label] > 0:
            ax.scatter([t1[effort.label]], [t1[acc.label]], s=90, marker="*", color=colour, edgecolors="black",
                       linewidths=0.6, zorder=6, label=star)
    if not drawn:
        return None
    ax.set_yscale("log")
    ax.set_xlabel(_axis(effort))
    ax.set_ylabel(_axis(acc))
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(f"{tune.path}: Pareto fronts (lines), feasible trials (dots), Table 1 (stars)", fontsize=9)
    legend_below(fig, [ax], ncol=3)
    return save(fig, path)


def hypervolume_figure(tune: TuneSpec, trials: Any, validation: Any, out_dir: Path) -> Path | None:
    objectives = tune.fronts()[0]
    sc = scale(tune, trials, objectives)
    if sc is None:
        return None
    fig = new_figure(figsize=(7.5, 5.0))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.11, right=0.97, top=0.91, bottom=0.26)
    names = list(dict.fromkeys(s.name for s in tune.searches))
    for c in tune.controllers:
        colour, _, label = styles()[c]
        for s in tune.searches:
            curve = volume_curve(trials, c, s.label, objectives, sc)
            if curve:
                n, v = zip(*curve)
                ls = LINE_STYLES[names.index(s.name) % len(LINE_STYLES)]
                ax.plot(n, v, color=colour, ls=ls, lw=1.0, label=f"{label}, {s.name}")
    ax.set_xlabel("trials of the search")
    ax.set_ylabel("normalised hypervolume of front 1")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{tune.path}: hypervolume against trials ({' vs '.join(o.label for o in objectives)})",
                 fontsize=9)
    legend_below(fig, [ax], ncol=3)
    return save(fig, out_dir / "hypervolume.png")


def validation_figure(tune: TuneSpec, trials: Any, validation: Any, out_dir: Path) -> Path | None:
    if validation is None or tune.validation is None:
        return None
    acc = tune.fronts()[0][0]
    plants = ["nominal"] + (["mc"] if tune.validation.monte_carlo is not None else [])
    sets = [(s, p) for s in tune.validation.scenarios for p in plants]
    fig = new_figure(figsize=(4.2 * len(sets) + 0.8, 4.8))
    axes = fig.subplots(1, len(sets), squeeze=False)[0]
    fig.subplots_adjust(left=0.1, right=0.97, top=0.88, bottom=0.3, wspace=0.35)
    chosen = validated(tune, trials)
    drawn = False
    for ax, (scenario, plant) in zip(axes, sets):
        lo, hi = np.inf, 0.0
        for c in tune.controllers:
            colour, _, label = styles()[c]
            xs: list[float] = []
            ys: list[float] = []
            x1: list[float] = []
            y1: list[float] = []
            for r in (r for r in chosen if r["controller"] == c):
                v = validation_of(tune, r, validation)
                v = v[(v["scenario"] == scenario) & (v["plant"] == plant) & (v["status"] == "ok")]
                y = v[acc.label].dropna().to_numpy(dtype=float)
                if not y.size or not r[acc.label] > 0:
                    continue
                (x1 if r["search"] == TABLE1 else xs).append(float(r[acc.label]))
                (y1 if r["search"] == TABLE1 else ys).append(float(np.median(y)))
            if xs:
                ax.scatter(xs, ys, s=12, color=colour, alpha=0.8, label=label)
                drawn = True
            if x1:
                ax.scatter(x1, y1, s=90, marker="*", color=colour, edgecolors="black", linewidths=0.6, zorder=6,
                           label="Table 1's gains (in the law's colour)")
            both = [v for v in xs + ys + x1 + y1 if v > 0]
            if both:
                lo, hi = min(lo, min(both)), max(hi, max(both))
        if hi > 0:
            ax.plot([lo, hi], [lo, hi], color="#999999", lw=1.0, zorder=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"training: {_axis(acc)}", fontsize=8)
        ax.set_ylabel(f"validation{', median over the plants' if plant == 'mc' else ''}: {_axis(acc)}", fontsize=8)
        ax.set_title(f"{scenario}, {'Monte Carlo plants' if plant == 'mc' else 'nominal plant'}", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    if not drawn:
        return None
    fig.suptitle(f"{tune.path}: validated trials, training against validation", fontsize=10)
    legend_below(fig, list(axes), ncol=3)
    return save(fig, out_dir / "validation.png")
