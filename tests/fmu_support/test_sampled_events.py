"""A sampled block's samples as time events (FMI 3.0 Event Mode), on the toy Summer's closed form.

Summer: y = s_k + k u_k, s_{k+1} = s_k + k u_k, so after samples 0 .. K-1, s = k (u_0 + ... + u_{K-1}).
A sample taken by ``update_discrete_states`` at t_k, then the step from t_k, gives what the step
alone gives; the FMU's time stays t_k until the step; the event is due at every sample instant.
"""
from __future__ import annotations

import pytest

from tests.fmu_support.toys import Driver, Integrator, Summer

H = 1e-3


def test_update_discrete_states_takes_the_sample_of_t_k_once_and_the_step_only_moves_the_time():
    d = Driver(Summer).init()
    block = d.block
    assert block.event_due() and not block.taken  # t_0 is a sample instant whose sample is still to be taken
    d.set(u_1=3.0, u_2=4.0)
    assert d.get("y[1]", "y[2]") == [3.0, 8.0]
    assert block.update_discrete_states() == H  # the next sample instant
    assert block.s == [3.0, 8.0] and block.t == 0.0 and block.taken and not block.event_due()
    assert d.get("y[1]", "y[2]", "s[1]") == [3.0, 8.0, 0.0]  # the outputs hold sample 0
    assert block.update_discrete_states() == H and block.s == [3.0, 8.0]  # nothing more at t_0
    assert d.step(0.0, H) and block.s == [3.0, 8.0] and block.t == H
    assert block.event_due() and not block.taken
    d.set(u_1=1.0, u_2=1.0)
    assert block.update_discrete_states() == 2 * H and block.s == [4.0, 10.0]


def test_the_event_route_and_the_step_route_give_the_closed_form():
    u = [(0.5 * k, -0.25 * k) for k in range(10)]
    events, steps = Driver(Summer).init(), Driver(Summer).init()
    for k, (u1, u2) in enumerate(u):
        events.set(u_1=u1, u_2=u2)
        events.block.update_discrete_states()
        assert events.step(k * H, H)
        steps.set(u_1=u1, u_2=u2)
        assert steps.step(k * H, H)
        assert events.get("y[1]", "y[2]", "s[1]", "s[2]") == steps.get("y[1]", "y[2]", "s[1]", "s[2]")
    assert events.block.s == steps.block.s == [1.0 * sum(a for a, _ in u), 2.0 * sum(b for _, b in u)]


def test_after_the_event_a_step_of_n_periods_takes_n_minus_1_samples_and_a_short_one_ends_by_the_next_instant():
    d = Driver(Summer).init()
    d.set(u_1=1.0, u_2=1.0)
    d.block.update_discrete_states()
    assert d.step(0.0, 3 * H) and d.block.samples == 3 and d.block.s == [3.0, 6.0] and d.block.t == 3 * H
    d.block.update_discrete_states()
    assert d.step(3 * H, 0.4 * H) and d.block.samples == 4 and d.block.taken  # within the period of sample 3
    with pytest.raises(ValueError, match="after the next sample instant 0.004 s"):
        d.step(3.4 * H, 0.7 * H)
    e = Driver(Summer).init()
    e.block.update_discrete_states()
    assert e.step(0.0, 0.5 * H)
    with pytest.raises(ValueError, match="a sample step must start at the sample instant t_k = 0.0 s"):
        e.step(0.5 * H, H)  # would hold sample 0 beyond its period


def test_a_sample_with_a_non_finite_input_refuses_it_and_every_later_step():
    d = Driver(Summer).init()
    d.set(u_1=float("nan"), u_2=0.0)
    with pytest.raises(ValueError, match=r"input u\[1\] = nan is not allowed"):
        d.block.update_discrete_states()
    assert d.block.samples == 0 and d.block.error is not None
    with pytest.raises(RuntimeError, match="doStep is refused after the error"):
        d.step(0.0, H)


def test_a_continuous_block_has_no_events():
    d = Driver(Integrator).init()
    assert not d.block.HAS_EVENTS and not d.block.event_due() and d.block.update_discrete_states() is None
    assert Driver(Summer).block.HAS_EVENTS
