"""CommunicationGrid against hand-computed grids: exact points, rounding of h, t += h clocks, a final short step."""
from __future__ import annotations

import pytest

from fmu_support.grid import TOLERANCE, CommunicationGrid


def test_the_first_step_sets_h0_and_the_grid_points_are_t0_plus_k_h0():
    g = CommunicationGrid(0.25)  # binary fractions: every grid point below is exact
    assert (g.t0, g.h0, g.next) == (0.25, None, None)
    assert g.index(0.25, 0.125) == 0
    assert g.h0 == 0.125 and g.next == 0.375
    assert g.index(0.375, 0.125) == 1  # the step after the last one
    assert g.index(0.625, 0.125) == 3  # any grid point, not only the next
    assert g.next == 0.75
    assert g.end_of_step(0.75, 0.125) == 0.875
    assert g.snap(0.875, 0.125) == (0.875, 0.125)


@pytest.mark.parametrize("rel", [0.9e-7, -0.9e-7])
def test_a_step_within_rounding_of_the_grid_snaps_to_it(rel):
    g = CommunicationGrid(0.0)
    g.index(0.0, 0.125)
    t, h = 0.5 + rel * 0.125, 0.125 * (1 + rel)  # start and size both off by 0.9e-7 h0
    assert g.index(t, h) == 4
    assert g.snap(t, h) == (0.5, 0.125)
    assert g.end_of_step(t, h) == 0.625


@pytest.mark.parametrize("t, h", [(0.5, 0.125 * (1 + 1.1e-7)), (0.5 + 1.1e-7 * 0.125, 0.125),
                                  (0.5, 0.0625), (0.5625, 0.125)])
def test_a_step_off_the_grid_by_more_than_the_tolerance_is_taken_as_given(t, h):
    g = CommunicationGrid(0.0)
    g.index(0.0, 0.125)
    assert g.index(t, h) is None
    assert g.next is None
    assert g.snap(t, h) == (t, h)
    assert g.end_of_step(t, h) == t + h
    assert g.h0 == 0.125  # an off-grid step never changes the grid
    assert g.index(0.75, 0.125) == 6  # and the grid is found again afterwards


def test_the_tolerance_is_1e_7_of_a_step():
    assert TOLERANCE == 1e-7


def test_a_t_plus_h_clock_is_snapped_to_k_h_and_its_final_remainder_is_taken_as_given():
    """OMSimulator's clock: t += h from 0, the last step clamped at the stop time 2 s."""
    h, stop = 1e-3, 2.0
    g = CommunicationGrid(0.0)
    t, k, off = 0.0, 0, 0
    while t < stop:
        t_next = min(t + h, stop)
        dt = t_next - t
        if k < 2000:
            off += t != k * h or dt != h  # the clock really is off the grid in the last bits
            assert g.snap(t, dt) == (k * h, h), k
            assert g.end_of_step(t, dt) == (k + 1) * h, k
        else:  # the remainder: 2 s is 2000 steps of h, but t += h reaches 1.9999999999998905
            assert k == 2000 and 1e-14 < dt < 1e-12
            assert g.index(t, dt) is None
            assert g.snap(t, dt) == (t, dt)
            assert g.end_of_step(t, dt) == stop
        t, k = t_next, k + 1
    assert k == 2001 and off > 1000


def test_a_final_short_step_after_grid_steps_is_taken_as_given():
    g = CommunicationGrid(0.0)
    for k in range(4):
        assert g.end_of_step(k * 0.25, 0.25) == (k + 1) * 0.25
    assert g.end_of_step(1.0, 0.1) == 1.1
    assert g.snap(1.0, 0.1) == (1.0, 0.1)


def test_snap_and_end_of_step_agree_on_consecutive_steps():
    """snap's fast path (the step right after the last one) gives what index gives."""
    a, b = CommunicationGrid(0.0), CommunicationGrid(0.0)
    t = 0.0
    for k in range(50):
        t_a, h_a = a.snap(t, 1e-3)
        assert (t_a, h_a) == (k * 1e-3, 1e-3)
        assert b.end_of_step(t, 1e-3) == (k + 1) * 1e-3
        t += 1e-3


def test_a_grid_without_a_positive_step_matches_nothing():
    g = CommunicationGrid(0.0)
    assert g.index(0.0, 0.0) is None
    assert g.end_of_step(0.0, 0.0) == 0.0
