"""ContinuousBlock's exchange rule, through the toy Integrator (z' = u, so z(t + dt) = z(t) + u dt) in this process."""
from __future__ import annotations

import pytest

from tests.fmu_support.toys import Driver, Integrator

H = 1e-3


def test_outputs_follow_the_parameters_in_initialization_mode_and_the_start_time_after_setup():
    d = Driver(Integrator)
    assert d.get("z[1]", "time[1]") == [0.0, 0.0]
    d.slave.set_real([d.vr["z0"]], [2.5])
    assert d.get("z[1]", "z[2]") == [2.5, 2.5]
    d.slave.set_real([d.vr["rate"]], [-1.0])  # not allowed: the outputs keep the last allowed values
    assert d.get("z[1]") == [2.5]
    late = Driver(Integrator)
    late.slave.setup_experiment(0.5, None, None)
    assert late.get("time[1]", "time[2]") == [0.5, 0.5]


def test_a_failed_initialization_refuses_steps_and_leaves_the_parameters_settable():
    d = Driver(Integrator, start={"rate": -1.0})
    with pytest.raises(ValueError, match=r"rate = -1.0 is not allowed: must be > 0"):
        d.init()
    d.slave.set_real([d.vr["rate"]], [1.0])  # initialization did not complete: the parameters are not fixed yet
    d.init()
    assert d.step(0.0, H)
    d = Driver(Integrator, start={"rate": -1.0})
    with pytest.raises(ValueError):
        d.init()
    with pytest.raises(RuntimeError, match=r"doStep is refused before fmi2ExitInitializationMode has succeeded"):
        d.step(0.0, H)


def test_a_t_plus_h_clock_is_integrated_on_the_grid_and_its_remainder_as_given():
    """OMSimulator's clock (t += h from 0, clamped at 2 s), no stop time: z and time after every step."""
    d = Driver(Integrator).init()
    d.set(u_1=0.5, u_2=-0.25)
    t, k = 0.0, 0
    z = 0.0
    while t < 2.0:
        t_next = min(t + H, 2.0)
        dt = t_next - t
        assert d.step(t, dt)
        if k < 2000:
            z += 0.5 * H  # the grid's own step
            assert d.get("time[1]", "time[2]") == [k * H + H] * 2  # the toy's time: snapped start + h0
        else:
            assert 1e-14 < dt < 1e-12
            z += 0.5 * dt  # the remainder, integrated as given
            assert d.get("time[1]") == [t + dt] == [2.0]
        assert d.get("z[1]") == [z]
        t, k = t_next, k + 1
    assert k == 2001
    assert d.get("z[1]", "z[2]") == pytest.approx([0.5 * 2.0, -0.25 * 2.0], rel=1e-12)
    assert d.slave.terminate() is None


def test_a_variable_step_is_integrated_as_given_and_the_grid_is_found_again():
    d = Driver(Integrator).init()
    d.set(u_1=1.0, u_2=1.0)
    assert d.step(0.0, 0.25) and d.step(0.25, 0.25)
    assert d.step(0.5, 0.1)  # off the grid
    assert d.get("z[1]", "time[1]") == [0.6, 0.6]
    assert d.step(0.6, 0.25)  # t0 + k h0 + 0.1: off the grid too
    assert d.get("time[1]") == [0.85]
    assert d.step(0.85, 0.15) and d.step(1.0, 0.25)  # back on the grid at 1.0
    assert d.get("time[1]") == [1.25]


@pytest.mark.parametrize("t, dt, message", [
    (1e-3, H, r"currentCommunicationPoint 0.001 s is not the FMU's current time 0.0 s"),
    (0.0, 0.0, r"expected a finite currentCommunicationPoint and a finite communicationStepSize > 0, got 0.0 s and "
               r"0.0 s"),
    (0.0, float("nan"), r"got 0.0 s and nan s"),
    (float("inf"), H, r"got inf s and 0.001 s"),
])
def test_a_step_that_does_not_start_at_the_fmus_time_or_is_not_positive_is_refused(t, dt, message):
    d = Driver(Integrator).init()
    with pytest.raises(ValueError, match=message):
        d.step(t, dt)
    with pytest.raises(RuntimeError, match=r"doStep is refused after the error .ValueError: "):
        d.step(0.0, H)  # every later step


def test_a_step_within_rounding_of_the_fmus_time_is_taken():
    d = Driver(Integrator).init()
    d.step(0.0, H)
    assert d.step(H * (1 + 0.9e-7), H)
    assert d.get("time[1]") == [2 * H]  # snapped to the grid


def test_a_non_finite_output_refuses_the_step_and_names_the_output():
    d = Driver(Integrator, start={"z0": 1e308}).init()
    d.set(u_1=1e308, u_2=0.0)
    with pytest.raises(ArithmeticError, match=r"output z\[1\] = inf is not finite \(inputs: u\[1\] = 1e\+308, "
                                              r"u\[2\] = 0.0\)"):
        d.step(0.0, 2.0)
    assert d.block.error.startswith("ArithmeticError: output z[1] = inf")


def test_set_state_recovers_after_a_refused_step():
    d = Driver(Integrator).init()
    d.set(u_1=2.0, u_2=2.0)
    d.step(0.0, H)
    saved = d.slave._get_fmu_state()
    with pytest.raises(ValueError):
        d.step(0.5, H)
    d.slave._set_fmu_state(saved)
    assert d.block.error is None and d.block.t == H
    assert d.step(H, H)
    assert d.get("z[1]", "time[1]") == [2.0 * 2 * H, 2 * H]
