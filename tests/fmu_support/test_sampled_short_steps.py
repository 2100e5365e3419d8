"""SampledBlock's short steps: a rounding remainder, a final step with or without a stop time, what is refused.

The rule (SampledBlock's docstring): a step shorter than h (not within 1e-7 h of it) takes no
sample and changes nothing but the FMU's time; it must end by the next sample instant
t_{k+1} and, when setupExperiment gave one, by the stop time (both within 1e-7 h).
Summer's closed form: tests/fmu_support/toys.py.
"""
from __future__ import annotations

import pytest

from tests.fmu_support.toys import Driver, Summer

H = 1e-3
TOL = 1e-7 * H
OUTPUTS = ("y[1]", "y[2]", "s[1]", "s[2]")


def started(stop: float | None = None) -> Driver:
    return Driver(Summer, stop=stop).init()


def inputs(k: int) -> dict[str, float]:
    return {"u_1": 0.001 * (k % 11), "u_2": -0.002 * (k % 7)}


@pytest.mark.parametrize("stop", [None, 2.0])
def test_omsimulators_2_s_clock_ends_with_a_remainder_that_holds_the_outputs(stop):
    """t += h from 0, clamped at 2 s; the host sets the inputs and reads before each step (Gauss-Seidel)."""
    d = started(stop)
    t, k = 0.0, 0
    s = [0.0, 0.0]
    while t < 2.0:
        t_next = min(t + H, 2.0)
        dt = t_next - t
        d.set(**inputs(k))
        before = d.get(*OUTPUTS)
        assert d.step(t, dt)
        if k < 2000:
            u = inputs(k)
            s = [s[0] + u["u_1"], s[1] + 2 * u["u_2"]]
        t, k = t_next, k + 1
    assert k == 2001 and 1e-14 < dt < 1e-12  # the last step was the remainder
    assert d.block.samples == 2000 and d.block.s == s  # no sample taken by the remainder
    assert d.block.t == 2.0
    assert d.get(*OUTPUTS) == before  # the outputs hold: those read before the remainder
    d.set(**inputs(2000))  # the same inputs again: still sample 2000, nothing was committed
    assert d.get(*OUTPUTS) == before
    assert d.slave.terminate() is None


def test_a_remainder_within_rounding_of_t_k_keeps_the_sample_grid():
    d = started()
    d.set(u_1=1.0, u_2=1.0)
    d.step(0.0, H)
    assert d.step(H, 1e-13)
    assert d.block.samples == 1 and d.block.t == H + 1e-13
    assert d.step(H + 1e-13, H - 1e-13)  # within rounding of h, from within rounding of t_1: sample 1
    assert d.block.samples == 2 and d.block.t == 2 * H and d.block.s == [2.0, 4.0]


def test_short_steps_without_a_stop_time_hold_the_outputs_up_to_the_next_sample_instant():
    d = started()
    d.set(u_1=1.0, u_2=1.0)
    d.step(0.0, H)
    d.set(u_1=3.0, u_2=3.0)
    held = d.get(*OUTPUTS)
    assert held == [4.0, 8.0, 0.0, 0.0]
    assert d.step(H, 0.5 * H)  # from t_1: no sample
    assert d.get(*OUTPUTS) == held and d.block.samples == 1 and d.block.t == 1.5 * H
    assert d.step(1.5 * H, 0.5 * H)  # ends at t_2 exactly: still sample 1's period
    assert d.get(*OUTPUTS) == held and d.block.samples == 1 and d.block.s == [1.0, 2.0]
    with pytest.raises(ValueError, match=r"communication step 0.00025 s from 0.002 s ends at 0.00225\d* s, after the "
                                         r"next sample instant 0.002 s: a step shorter than the summer's "
                                         r"sample_period 0.001 s takes no sample and must end by the next sample "
                                         r"instant"):
        d.step(2 * H, 0.25 * H)


def test_a_short_step_that_would_pass_the_next_sample_instant_is_refused():
    d = started()
    d.step(0.0, H)
    assert d.step(H, 0.6 * H)
    with pytest.raises(ValueError, match=r"ends at 0.0022\d* s, after the next sample instant 0.002 s"):
        d.step(1.6 * H, 0.6 * H)
    with pytest.raises(RuntimeError, match=r"doStep is refused after the error"):
        d.step(1.6 * H, 0.1 * H)


def test_after_a_short_step_a_sample_step_is_refused():
    d = started()
    d.step(0.0, H)
    d.step(H, 0.5 * H)
    with pytest.raises(ValueError, match=r"a sample step must start at the sample instant t_k = 0.001 s, not at "
                                         r"0.0015 s: after a step shorter than the sample period only further such "
                                         r"steps up to the next sample instant 0.002 s are allowed"):
        d.step(1.5 * H, H)


@pytest.mark.parametrize("dt", [1e-13, 0.3 * H, H * (1 - 1.1e-7)])
def test_a_step_shorter_than_h_by_any_amount_is_a_short_step(dt):
    d = started()
    d.set(u_1=1.0, u_2=1.0)
    before = d.get(*OUTPUTS)
    assert d.step(0.0, dt)
    assert d.block.samples == 0 and d.block.t == dt and d.get(*OUTPUTS) == before


def test_with_a_stop_time_a_short_step_must_also_end_by_it():
    d = started(stop=1.3 * H)
    d.step(0.0, H)
    with pytest.raises(ValueError, match=r"communication step 0.0005 s from 0.001 s ends at 0.0015 s, after the stop "
                                         r"time 0.0013\d* s of setupExperiment"):
        d.step(H, 0.5 * H)
    d = started(stop=1.3 * H)
    d.step(0.0, H)
    assert d.step(H, 1.3 * H - H)  # ends at the stop time
    assert d.step(1.3 * H, 0.5 * TOL)  # within rounding of it


def test_the_outputs_after_a_short_step_are_the_held_sample_also_when_the_inputs_were_set_but_not_read():
    """A Jacobi host reads after the step and sets afterwards: the short step changes nothing of that either."""
    a, b = started(), started()
    for d in (a, b):
        d.set(u_1=1.0, u_2=1.0)
        d.step(0.0, H)
        d.set(u_1=2.0, u_2=5.0)
    a.step(H, 1e-13)
    assert a.get(*OUTPUTS) == b.get(*OUTPUTS) == [3.0, 12.0, 0.0, 0.0]
