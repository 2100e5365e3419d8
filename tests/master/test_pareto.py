"""The Pareto filter and the hypervolume of master.pareto against independent references: a brute-force
O(n^2) filter, hand-computed areas, inclusion-exclusion, Monte Carlo and Optuna's own hypervolume."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from master.studies.pareto import feasible_front, hypervolume, non_dominated


def brute_force_front(points: np.ndarray, keep_duplicates: bool = True) -> list[int]:
    """Straight from the definition: i is kept unless some j is <= in every objective and < in one."""
    keep = []
    for i, p in enumerate(points):
        dominated = any(np.all(q <= p) and np.any(q < p) for q in points)
        copy_before = any(np.array_equal(points[j], p) for j in range(i))
        if not dominated and (keep_duplicates or not copy_before):
            keep.append(i)
    return keep


def point_sets(m: int):
    """Random point sets in m objectives: small integers (many ties and duplicates) and continuous values."""
    rng = np.random.default_rng(100 + m)
    for _ in range(80):
        n = int(rng.integers(1, 40))
        yield rng.integers(0, 5, size=(n, m)).astype(float)
    for _ in range(30):
        n = int(rng.integers(1, 60))
        yield rng.random((n, m))
    for _ in range(10):  # a front along an anti-diagonal, with duplicated rows and shuffled order
        x = rng.random(15)
        base = np.column_stack(([x, 1 - x] + [rng.random(15) for _ in range(m - 2)])[:m])
        yield rng.permutation(np.vstack([base, base[:5]]))


@pytest.mark.parametrize("m", [1, 2, 3, 4])
@pytest.mark.parametrize("keep_duplicates", [True, False])
def test_the_filter_agrees_with_the_brute_force_filter(m, keep_duplicates):
    for pts in point_sets(m):
        assert pts.shape[1] == m
        got = non_dominated(pts, keep_duplicates=keep_duplicates)
        assert got.tolist() == brute_force_front(pts, keep_duplicates), pts


def test_ties_and_duplicates_follow_the_documented_rule():
    pts = np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 3.0], [2.0, 2.0], [0.0, 5.0], [3.0, 1.0]])
    # (1, 2) twice: neither copy dominates the other; (1, 3) and (2, 2) tie (1, 2) in one objective and are worse
    # in the other: dominated
    assert non_dominated(pts).tolist() == [0, 1, 4, 5]
    assert non_dominated(pts, keep_duplicates=False).tolist() == [0, 4, 5]
    assert non_dominated(np.array([[1.0, np.inf], [2.0, np.inf]])).tolist() == [0]
    assert non_dominated(np.zeros((0, 3))).tolist() == []


def test_the_feasible_front_ignores_infeasible_points_and_indexes_all_rows():
    pts = np.array([[0.0, 0.0], [1.0, 3.0], [np.nan, 1.0], [2.0, 2.0], [3.0, 1.0], [2.5, 2.5]])
    feasible = np.array([False, True, False, True, True, True])
    # the infeasible (0, 0) would dominate every point; it must not remove any
    assert feasible_front(pts, feasible).tolist() == [1, 3, 4]
    assert feasible_front(pts, np.zeros(6, dtype=bool)).tolist() == []
    with pytest.raises(ValueError, match=r"feasible of shape \(5,\)"):
        feasible_front(pts, feasible[:5])


def test_bad_input_is_a_one_line_error():
    with pytest.raises(ValueError, match=r"points row 1 = \[1.0, nan\] is not allowed: an objective is NaN"):
        non_dominated([[0.0, 1.0], [1.0, np.nan]])
    with pytest.raises(ValueError, match=r"points of shape \(3,\) is not allowed"):
        non_dominated([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"reference \[1.0\] is not allowed: give 2 finite numbers"):
        hypervolume([[0.0, 0.0]], [1.0])


def test_the_2d_hypervolume_of_a_hand_computed_case():
    pts = np.array([[1.0, 5.0], [2.0, 3.0], [4.0, 2.0],
                    [3.0, 4.0],   # dominated by (2, 3): adds nothing
                    [2.0, 3.0],   # a duplicate: adds nothing
                    [7.0, 0.0],   # beyond the reference in objective 1: adds nothing
                    [6.0, 1.0]])  # on the reference's boundary: adds nothing
    ref = np.array([6.0, 6.0])
    # slabs along objective 1 under the staircase of the front (1, 5), (2, 3), (4, 2):
    #   x in [1, 2]: height 6 - 5 = 1 -> 1 * 1 = 1
    #   x in [2, 4]: height 6 - 3 = 3 -> 2 * 3 = 6
    #   x in [4, 6]: height 6 - 2 = 4 -> 2 * 4 = 8
    # total 1 + 6 + 8 = 15
    assert hypervolume(pts, ref) == 15.0
    # one point: the box (6 - 2) * (6 - 3) = 12
    assert hypervolume([[2.0, 3.0]], ref) == 12.0
    assert hypervolume([[7.0, 0.0]], ref) == 0.0
    assert hypervolume(np.zeros((0, 2)), ref) == 0.0


def inclusion_exclusion(points: np.ndarray, ref: np.ndarray) -> float:
    """Volume of the union of the boxes [p, ref] as the signed sum over every subset of the intersections."""
    pts = points[np.all(points < ref, axis=1)]
    total = 0.0
    for k in range(1, len(pts) + 1):
        for subset in itertools.combinations(range(len(pts)), k):
            corner = pts[list(subset)].max(axis=0)
            total += (-1) ** (k + 1) * float(np.prod(ref - corner))
    return total


@pytest.mark.parametrize("m", [2, 3, 4, 5])
def test_the_nd_hypervolume_agrees_with_inclusion_exclusion(m):
    rng = np.random.default_rng(7 * m)
    ref = np.full(m, 1.1)
    for _ in range(30):
        n = int(rng.integers(1, 11))
        pts = rng.integers(0, 6, size=(n, m)) / 5.0 if rng.random() < 0.5 else rng.random((n, m))
        assert hypervolume(pts, ref) == pytest.approx(inclusion_exclusion(pts, ref), rel=1e-12, abs=1e-15)


def test_the_3d_hypervolume_agrees_with_a_monte_carlo_estimate():
    rng = np.random.default_rng(3)
    x = rng.random((40, 2))
    pts = np.column_stack([x, 1.5 - x.sum(axis=1) + 0.2 * rng.random(40)])  # a curved front and points above it
    ref = np.array([1.2, 1.2, 2.0])
    lo = pts.min(axis=0)
    box = float(np.prod(ref - lo))
    n = 400_000
    u = lo + (ref - lo) * rng.random((n, 3))
    dominated = np.zeros(n, dtype=bool)
    for p in pts:
        dominated |= np.all(p <= u, axis=1)
    share = dominated.mean()
    estimate = box * share
    sigma = box * np.sqrt(share * (1 - share) / n)  # the standard error of the estimate
    assert abs(hypervolume(pts, ref) - estimate) < 4 * sigma, (hypervolume(pts, ref), estimate, sigma)


def test_the_nd_hypervolume_of_a_2d_front_lifted_to_3d_and_4d():
    rng = np.random.default_rng(11)
    pts = rng.random((50, 2))
    ref2 = np.array([1.0, 1.0])
    area = hypervolume(pts, ref2)
    # every point at the same height c in the extra objectives: the volume is the area times (r - c) per objective
    lifted3 = np.column_stack([pts, np.full(50, 0.25)])
    assert hypervolume(lifted3, [1.0, 1.0, 2.0]) == pytest.approx(area * 1.75, rel=1e-13)
    lifted4 = np.column_stack([pts, np.full(50, 0.25), np.full(50, -1.0)])
    assert hypervolume(lifted4, [1.0, 1.0, 2.0, 1.0]) == pytest.approx(area * 1.75 * 2.0, rel=1e-13)
    # objectives swapped: the same volume
    assert hypervolume(pts[:, ::-1], ref2) == pytest.approx(area, rel=1e-14)


@pytest.mark.parametrize("m", [2, 3, 4])
def test_the_hypervolume_agrees_with_optunas(m):
    optuna_hv = pytest.importorskip("optuna._hypervolume").compute_hypervolume
    rng = np.random.default_rng(20 + m)
    for _ in range(20):
        n = int(rng.integers(1, 80))
        pts = rng.random((n, m)) * rng.uniform(0.5, 3.0, size=m)
        ref = np.quantile(pts, 0.9, axis=0) if rng.random() < 0.5 else pts.max(axis=0) + 0.1
        inside = pts[np.all(pts < ref, axis=1)]  # Optuna asks every point to dominate the reference
        expected = optuna_hv(inside, ref) if len(inside) else 0.0
        assert hypervolume(pts, ref) == pytest.approx(expected, rel=1e-10, abs=1e-14)
