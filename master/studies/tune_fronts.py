"""A tune's trials read as fronts: each law's feasible non-dominated trials, the common hypervolume scale, the
hypervolume against trials, the most accurate trial under a budget, the trials to validate and their runs.

The report (:mod:`master.studies.tune_report`) and the figures (:mod:`master.studies.tune_figures`) of a tune
both read ``trials.csv`` and ``validation.csv`` through these functions.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .pareto import feasible_front, hypervolume
from .tune_spec import TABLE1, UNCOUNTED, Objective, TuneSpec

TINY = 1e-300  # an objective value of 0 counts as this on the log scale


# ------------------------------------------------------------------ fronts and hypervolume
def points(df: Any, objectives: Sequence[Objective]) -> np.ndarray:
    """The rows' objective values, shape (rows, objectives) (NaN where not defined)."""
    return df[[o.label for o in objectives]].to_numpy(dtype=float)


def usable(df: Any, objectives: Sequence[Objective]) -> np.ndarray:
    """Feasible rows whose objectives are all defined: the rows that may enter a front."""
    return df["feasible"].to_numpy(dtype=bool) & np.isfinite(points(df, objectives)).all(axis=1)


def tuned(trials: Any) -> Any:
    """The trials of the searches, without the Table 1 points."""
    return trials[trials["search"] != TABLE1]


def front(trials: Any, controller: str, objectives: Sequence[Objective]) -> Any:
    """A law's feasible, non-dominated trials over every search, the most accurate first."""
    df = tuned(trials)
    df = df[df["controller"] == controller]
    idx = feasible_front(np.nan_to_num(points(df, objectives), nan=np.inf), usable(df, objectives))
    labels = [o.label for o in objectives]
    return df.iloc[idx].sort_values(labels, kind="stable")


@dataclasses.dataclass(frozen=True)
class Scale:
    """The normalisation of a front set's hypervolume: log10, from ``ideal`` (0) to ``reference`` (1)."""

    ideal: np.ndarray
    reference: np.ndarray

    def z(self, values: np.ndarray) -> np.ndarray:
        lo, hi = np.log10(self.ideal), np.log10(self.reference)
        span = np.where(hi > lo, hi - lo, 1.0)
        return (np.log10(np.maximum(values, TINY)) - lo) / span

    def volume(self, values: np.ndarray) -> float:
        """The normalised hypervolume of ``values`` (rows of objective values; the dominated ones add nothing)."""
        if len(values) == 0:
            return 0.0
        return hypervolume(self.z(np.asarray(values, dtype=float)), np.ones(len(self.ideal)))


def scale(tune: TuneSpec, trials: Any, objectives: Sequence[Objective]) -> Scale | None:
    """The common normalisation of every law's hypervolume on ``objectives`` (None without any front point)."""
    fronts = [points(front(trials, c, objectives), objectives) for c in tune.controllers]
    union = np.vstack(fronts) if fronts else np.zeros((0, len(objectives)))
    if not len(union):
        return None
    ideal = np.maximum(union.min(axis=0), TINY)
    reference = 1.1 * union.max(axis=0)
    for k, o in enumerate(objectives):
        maxima = [c.max for c in tune.constraints if c.objective.label == o.label]
        if maxima:
            reference[k] = min(maxima)
    reference = np.maximum(reference, ideal * (1 + 1e-12))
    return Scale(ideal, reference)


def first_trials(trials: Any, fraction: float) -> Any:
    """``trials`` as they stood after ``fraction`` of each search's budget: each (law, search)'s first
    ``ceil(fraction x n)`` counted trials (by trial number; the refused and interrupted ones it drew before them
    kept), and every Table 1 point."""
    keep = np.zeros(len(trials), dtype=bool)
    counted = ~trials["status"].isin(UNCOUNTED).to_numpy() if "status" in trials else np.ones(len(trials), bool)
    for (_, search), idx in trials.groupby(["controller", "search"], sort=False).indices.items():
        if search == TABLE1:
            keep[idx] = True
            continue
        idx = idx[np.argsort(trials["trial"].to_numpy()[idx], kind="stable")]
        n = int(counted[idx].sum())
        if n == 0:
            continue
        last = np.flatnonzero(counted[idx])[max(1, math.ceil(fraction * n)) - 1]
        keep[idx[:last + 1]] = True
    return trials[keep]


def volume_curve(trials: Any, controller: str, search: str, objectives: Sequence[Objective], sc: Scale,
                 checkpoints: int = 50, fractions: Sequence[float] | None = None) -> list[tuple[int, float]]:
    """``(n, hypervolume of the first n trials of the search)``, n counting the trials the budget counts (not the
    refused ones): at up to ``checkpoints`` points, or at the given ``fractions`` of its trials (rounded up)."""
    df = trials[(trials["controller"] == controller) & (trials["search"] == search)].sort_values("trial")
    if "status" in df:
        df = df[~df["status"].isin(UNCOUNTED)]  # the trials the budget counts
    ok = usable(df, objectives)
    pts = points(df, objectives)
    n_all = len(df)
    if n_all == 0:
        return []
    if fractions is not None:
        marks = [max(1, int(math.ceil(f * n_all))) for f in fractions]
    else:
        marks = sorted({int(round(x)) for x in np.linspace(1, n_all, min(n_all, checkpoints))})
    return [(n, sc.volume(pts[:n][ok[:n]])) for n in marks]


def dominated_front(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether front ``a`` is dominated by front ``b``: every point of ``a`` is dominated by or equal to a point of
    ``b``, and one is dominated."""
    if not len(a) or not len(b):
        return False
    strict = False
    for p in a:
        no_worse = np.all(b <= p, axis=1)
        if not no_worse.any():
            return False
        strict |= bool(np.any(no_worse & np.any(b < p, axis=1)))
    return strict


# ------------------------------------------------------------------ budgets, validation, Table 1
def table1(trials: Any, controller: str) -> Any:
    """The law's Table 1 point (a row of trials.csv), or None."""
    rows = trials[(trials["controller"] == controller) & (trials["search"] == TABLE1)]
    return rows.iloc[0] if len(rows) else None


def budgets(tune: TuneSpec, trials: Any, effort: Objective) -> list[float]:
    """The budgets of ``effort``: the file's, else the finite Table 1 values of the laws."""
    if effort.label in tune.budgets:
        return tune.budgets[effort.label]
    values = [t[effort.label] for c in tune.controllers if (t := table1(trials, c)) is not None]
    return sorted({float(v) for v in values if np.isfinite(v)})


def best_under(trials: Any, controller: str, objectives: Sequence[Objective], budget: float | None) -> Any:
    """The law's most accurate feasible trial (least first objective, then least second) whose second objective
    is at most ``budget`` (any, with None); None if there is none."""
    df = tuned(trials)
    df = df[(df["controller"] == controller) & df["feasible"].astype(bool)]
    acc = objectives[0].label
    df = df[np.isfinite(df[acc].to_numpy(dtype=float))]
    if budget is not None:
        df = df[df[objectives[1].label].to_numpy(dtype=float) <= budget]
    if not len(df):
        return None
    return df.sort_values([o.label for o in objectives[:2]], kind="stable").iloc[0]


def validated(tune: TuneSpec, trials: Any) -> list[dict[str, Any]]:
    """The trials to validate, per law: the ``top`` most accurate points of each front (all without ``top``),
    the most accurate trial under each budget, and the Table 1 point."""
    out: dict[tuple[str, str, int], dict[str, Any]] = {}
    top = tune.validation.top if tune.validation is not None else None
    for c in tune.controllers:
        chosen = []
        for objectives in tune.fronts():
            rows = front(trials, c, objectives)
            chosen += list(rows.iloc[:top].to_dict("records") if top else rows.to_dict("records"))
            if len(objectives) >= 2:
                chosen += [r.to_dict() for b in budgets(tune, trials, objectives[1])
                           if (r := best_under(trials, c, objectives, b)) is not None]
        t1 = table1(trials, c)
        if t1 is not None:
            chosen.append(t1.to_dict())
        for r in chosen:
            out.setdefault((r["controller"], r["search"], int(r["trial"])), r)
    return list(out.values())


def validation_of(tune: TuneSpec, row: Any, validation: Any) -> Any:
    """The lines of validation.csv that hold a trial's validation runs."""
    params = {p.name: row[p.name] for p in tune.spaces[row["controller"]]}
    ids = [run.run_id for _, run in tune.validation_runs(row["controller"], params)]
    return validation[validation["run_id"].isin(ids)]
