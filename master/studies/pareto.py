"""Pareto fronts and hypervolume of objective vectors, every objective minimised (numpy only, FMI-free).

A point ``p`` *dominates* ``q`` when ``p[k] <= q[k]`` for every objective ``k`` and
``p[k] < q[k]`` for at least one. The Pareto set of a set of points is the points that no
other point dominates.

Ties and duplicates: two points equal in every objective do not dominate each other, so
every copy of a non-dominated point is in the Pareto set (``keep_duplicates=True``, the
default); with ``keep_duplicates=False`` only the copy with the lowest index is kept. A point
that ties another in some objectives and is better in none is dominated by it.

The hypervolume of a set against a reference point ``r`` is the Lebesgue measure of the
region that the set dominates and that dominates ``r``: the union of the boxes
``[p, r]`` over the points ``p``. A point that does not dominate ``r`` strictly in every
objective (``p[k] >= r[k]`` for some ``k``) adds no volume and is ignored.

- :func:`non_dominated`: indices of the Pareto set.
- :func:`feasible_front`: the same over the feasible points only (indices into all points).
- :func:`hypervolume`: the exact hypervolume, by a sweep in 2-D and by slicing in n-D.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def _as_points(points: ArrayLike, name: str = "points") -> np.ndarray:
    """``points`` as a float array of shape (n, m), m >= 1, with no NaN (ValueError otherwise)."""
    a = np.asarray(points, dtype=float)
    if a.ndim != 2 or a.shape[1] < 1:
        raise ValueError(f"{name} of shape {a.shape} is not allowed: give an array of shape (n_points, n_objectives)")
    bad = np.flatnonzero(np.isnan(a).any(axis=1))
    if bad.size:
        raise ValueError(f"{name} row {int(bad[0])} = {a[bad[0]].tolist()} is not allowed: an objective is NaN "
                         "(mark such points infeasible)")
    return a


def non_dominated(points: ArrayLike, keep_duplicates: bool = True) -> np.ndarray:
    """Indices of the points that no other point dominates (all objectives minimised).

    Parameters
    ----------
    points : array_like, shape (n, m)
        ``n`` points of ``m`` objective values; no NaN (``+inf`` is allowed, it is worse than any number).
    keep_duplicates : bool, optional
        Return every copy of a non-dominated point (default), or only the copy with the lowest index.

    Returns
    -------
    numpy.ndarray of int, shape (k,)
        The indices of the Pareto set, ascending.

    Raises
    ------
    ValueError
        If ``points`` is not 2-D or holds a NaN.

    Notes
    -----
    A point can be dominated only by a point that precedes it in lexicographic order, and a
    point dominated by a dominated point is dominated by a point of the front, so one pass in
    lexicographic order compares each point with the front found so far: O(n k m) for a front
    of k points, O(n log n) in 2-D (a sweep with the running minimum of the second objective).
    """
    a = _as_points(points)
    n, m = a.shape
    if n == 0:
        return np.zeros(0, dtype=int)
    order = np.lexsort(a.T[::-1])  # first objective, then the second, ...
    keep = np.zeros(n, dtype=bool)
    if m == 1:
        best = a[order[0], 0]
        keep[a[:, 0] == best] = True
        if not keep_duplicates:
            keep[:] = False
            keep[order[0]] = True
        return np.flatnonzero(keep)
    if m == 2:
        # the least second objective so far, best_y, first reached (at the least first objective) at best_x;
        # the first point in lexicographic order is never dominated
        best_x, best_y = a[order[0]]
        keep[order[0]] = True
        for i in order[1:]:
            x, y = a[i]
            if y < best_y:
                keep[i] = True
                best_x, best_y = x, y
            elif y == best_y and x == best_x and keep_duplicates:
                keep[i] = True  # a copy of the front point that set best_y
        return np.flatnonzero(keep)
    front = np.empty((0, m))
    for i in order:
        p = a[i]
        no_worse = np.all(front <= p, axis=1)
        if np.any(no_worse & np.any(front < p, axis=1)):
            continue  # dominated
        if np.any(no_worse) and not keep_duplicates:
            continue  # equal to a front point already kept
        keep[i] = True
        front = np.vstack([front, p])
    return np.flatnonzero(keep)


def feasible_front(points: ArrayLike, feasible: ArrayLike, keep_duplicates: bool = True) -> np.ndarray:
    """Indices of the feasible points that no other feasible point dominates.

    Parameters
    ----------
    points : array_like, shape (n, m)
        Objective values (minimised); infeasible rows may hold NaN, feasible rows may not.
    feasible : array_like of bool, shape (n,)
        Whether each point is feasible; infeasible points never enter the front and dominate nothing.
    keep_duplicates : bool, optional
        As in :func:`non_dominated`.

    Returns
    -------
    numpy.ndarray of int, shape (k,)
        Indices into ``points`` (all rows, not only the feasible ones), ascending.
    """
    a = np.asarray(points, dtype=float)
    if a.ndim != 2:
        raise ValueError(f"points of shape {a.shape} is not allowed: give an array of shape (n_points, n_objectives)")
    ok = np.asarray(feasible)
    if ok.dtype != bool or ok.shape != a.shape[:1]:
        raise ValueError(f"feasible of shape {ok.shape} and type {ok.dtype} is not allowed: give one bool per "
                         f"point, shape ({a.shape[0]},)")
    rows = np.flatnonzero(ok)
    return rows[non_dominated(a[rows], keep_duplicates)]


def hypervolume(points: ArrayLike, reference: ArrayLike) -> float:
    """The exact hypervolume that ``points`` dominate up to ``reference`` (all objectives minimised).

    Parameters
    ----------
    points : array_like, shape (n, m)
        Objective values, no NaN; dominated points and points that do not strictly dominate
        ``reference`` in every objective add nothing.
    reference : array_like, shape (m,)
        The reference point, finite; the volume is measured in the units of the objectives' product.

    Returns
    -------
    float
        The volume of the union of the boxes ``[p, reference]``; 0.0 when no point counts.

    Notes
    -----
    In 2-D a sweep over the points sorted by the first objective adds the slab between each
    point and the next under the running minimum of the second objective: O(n log n). In m > 2
    objectives the region is sliced along the last objective at each point's value; a slice
    between two consecutive values is the (m-1)-dimensional hypervolume of the points below it,
    computed the same way (the front is re-filtered above 2-D): O(n^(m-1) log n) time, O(n m)
    memory, exact up to floating-point rounding. Fronts of a few hundred points in 3 or 4
    objectives take well under a second.
    """
    a = _as_points(points)
    r = np.asarray(reference, dtype=float)
    if r.shape != (a.shape[1],) or not np.isfinite(r).all():
        raise ValueError(f"reference {r.tolist()} is not allowed: give {a.shape[1]} finite numbers, one per "
                         "objective")
    a = a[np.all(a < r, axis=1)]
    if len(a) == 0:
        return 0.0
    a = a[non_dominated(a, keep_duplicates=False)]
    return float(_slice(a, r))


def _sweep(a: np.ndarray, r: np.ndarray) -> float:
    """2-D hypervolume of points that all dominate ``r`` (dominated points allowed)."""
    a = a[np.lexsort((a[:, 1], a[:, 0]))]
    x_next = np.append(a[1:, 0], r[0])
    y_min = np.minimum.accumulate(a[:, 1])
    return float(np.sum((x_next - a[:, 0]) * (r[1] - y_min)))


def _slice(a: np.ndarray, r: np.ndarray) -> float:
    """Hypervolume of points that all dominate ``r`` strictly, by slicing along the last objective."""
    m = a.shape[1]
    if m == 1:
        return float(r[0] - a[:, 0].min())
    if m == 2:
        return _sweep(a, r)
    a = a[np.argsort(a[:, -1], kind="stable")]
    z = np.append(a[:, -1], r[-1])
    volume = 0.0
    for k in range(len(a)):
        depth = z[k + 1] - z[k]
        if depth > 0:
            below = a[: k + 1, :-1]
            if m > 3:
                below = below[non_dominated(below, keep_duplicates=False)]
            volume += depth * _slice(below, r[:-1])
    return volume
