"""SampledBlock's exchange rule, through the toy Summer in this process.

Summer's closed form (tests/fmu_support/toys.py): sample k gives y = s_k + k u_k and s = s_k;
committing it makes s_{k+1} = s_k + k u_k. The gains are k = (1, 2) unless set.
"""
from __future__ import annotations

import pytest

from tests.fmu_support.toys import Driver, Summer

H = 1e-3


def started(stop: float | None = None, **start: float) -> Driver:
    return Driver(Summer, stop=stop, start={n.replace("_", "[") + "]": v for n, v in start.items()}).init()


def test_gauss_seidel_order_gets_each_sample_at_once_and_the_step_commits_it():
    d = started()
    s = held = [0.0, 0.0]  # s_k, and the s outputs: they declare no input, so they hold sample k - 1 until the step
    for k in range(5):
        u = [0.5 * k, 1.0 - k]
        d.set(u_1=u[0], u_2=u[1])
        assert d.get("y[1]", "y[2]", "s[1]", "s[2]") == [s[0] + u[0], s[1] + 2 * u[1], *held]
        assert d.step(k * H, H)
        assert d.block.t == (k + 1) * H  # t0 + (k + 1) h
        held, s = s, [s[0] + u[0], s[1] + 2 * u[1]]
        assert d.block.s == s and d.get("s[1]", "s[2]") == held
    assert d.block.samples == 5


def test_after_a_step_the_outputs_hold_the_sample_until_an_input_they_declare_is_set():
    d = started()
    d.set(u_1=1.0, u_2=1.0)
    d.step(0.0, H)  # sample 0: y = 0 + k u = (1, 2), s = (0, 0); committed: s = (1, 2)
    held = [1.0, 2.0, 0.0, 0.0]
    assert d.get("y[1]", "y[2]", "s[1]", "s[2]") == held  # a Jacobi master reads these after the step
    d.set(v_1=7.0, v_2=8.0)  # no output declares v
    assert d.get("y[1]", "y[2]", "s[1]", "s[2]") == held
    d.set(u_1=3.0)  # y[1] declares u[1]: it moves to sample 1 with the inputs present
    assert d.get("y[1]", "y[2]", "s[1]", "s[2]") == [1.0 + 3.0, 2.0, 0.0, 0.0]
    d.set(u_2=3.0)
    assert d.get("y[2]") == [2.0 + 2 * 3.0]
    assert d.get("s[1]", "s[2]") == [0.0, 0.0]  # s declares no input: it moves with the step only
    d.step(H, H)
    assert d.get("y[1]", "y[2]", "s[1]", "s[2]") == [4.0, 8.0, 1.0, 2.0]


def test_reading_commits_nothing():
    a, b = started(), started()
    for d, reads in ((a, 0), (b, 5)):
        for k in range(3):
            d.set(u_1=1.0, u_2=2.0)
            for _ in range(reads):
                d.get("y[1]", "s[2]")
            d.step(k * H, H)
    assert a.block.s == b.block.s == [3.0, 12.0]


def test_a_step_of_n_sample_periods_takes_n_samples_with_the_inputs_held():
    d = started()
    d.set(u_1=1.0, u_2=0.5)
    assert d.step(0.0, 3 * H)
    assert d.block.samples == 3 and d.block.t == 3 * H and d.block.s == [3.0, 3.0]
    assert d.get("y[1]", "y[2]", "s[1]", "s[2]") == [3.0, 3.0, 2.0, 2.0]  # sample 2: y = s_2 + k u, s = s_2


@pytest.mark.parametrize("rel", [0.9e-7, -0.9e-7])
def test_a_sample_step_within_rounding_of_h_and_of_t_k_lands_on_the_grid(rel):
    d = started()
    d.set(u_1=1.0, u_2=1.0)
    d.step(0.0, H)
    assert d.step(H * (1 + rel), H * (1 + rel))
    assert d.block.t == 2 * H and d.block.samples == 2


def test_the_fast_path_and_the_rounded_clock_give_the_same_run():
    """Steps on the exact grid t_k = k h take the fast path; a t += h clock the checked one."""
    runs = []
    for exact in (True, False):
        d, t, out = started(), 0.0, []
        for k in range(300):
            d.set(u_1=(k % 7) * 0.1, u_2=-(k % 5) * 0.2)
            out.append(d.get("y[1]", "y[2]"))
            d.step(k * H if exact else t, H)
            t += H
        runs.append((out, d.block.s, d.block.samples))
    assert runs[0] == runs[1]


@pytest.mark.parametrize("dt", [1.5 * H, H * (1 + 1.1e-7), 2.5 * H])
def test_a_step_longer_than_h_that_is_no_whole_number_of_sample_periods_is_refused(dt):
    d = started()
    with pytest.raises(ValueError, match=rf"communication step {dt!r} s differs from the summer's sample_period "
                                         r"0.001 s"):
        d.step(0.0, dt)
    with pytest.raises(RuntimeError, match=r"doStep is refused after the error .ValueError: communication step"):
        d.step(0.0, H)  # and every later step
    assert d.block.samples == 0


def test_a_sample_step_must_start_at_the_fmus_time():
    d = started()
    with pytest.raises(ValueError, match=r"currentCommunicationPoint 0.0005 s is not the FMU's current time 0.0 s"):
        d.step(0.5 * H, H)


def test_non_finite_inputs_refuse_the_outputs_that_depend_on_them_and_every_step():
    d = started()
    d.set(u_1=float("nan"), u_2=1.0)
    with pytest.raises(ValueError, match=r"^input u\[1\] = nan is not allowed: inputs must be finite "
                                         r"\(output y\[1\] depends on it\)$"):
        d.get("y[1]")
    assert d.get("y[2]", "s[1]") == [2.0, 0.0]  # they do not depend on u[1]
    saved = d.slave._get_fmu_state()
    with pytest.raises(ValueError, match=r"^input u\[1\] = nan is not allowed: inputs must be finite$"):
        d.step(0.0, H)
    with pytest.raises(RuntimeError, match=r"doStep is refused after the error .ValueError: input u\[1\] = nan"):
        d.step(0.0, H)
    d.slave._set_fmu_state(saved)  # recovery: the state saved before the error
    d.set(u_1=1.0)
    assert d.step(0.0, H) and d.block.s == [1.0, 2.0]


def test_a_non_finite_input_that_no_output_declares_still_refuses_the_step():
    d = started()
    d.set(u_1=1.0, u_2=1.0, v_2=float("inf"))
    assert d.get("y[1]", "y[2]") == [1.0, 2.0]
    with pytest.raises(ValueError, match=r"^input v\[2\] = inf is not allowed: inputs must be finite$"):
        d.step(0.0, H)


def test_a_non_finite_output_is_refused_when_read_and_when_stepped():
    d = started(k_1=1e308)
    d.set(u_1=1e308, u_2=1.0)
    with pytest.raises(ArithmeticError, match=r"^output y\[1\] = inf is not finite \(inputs: u\[1\] = 1e\+308, "
                                              r"u\[2\] = 1.0, v\[1\] = 0.0, v\[2\] = 0.0\)$"):
        d.get("y[1]")
    with pytest.raises(ArithmeticError, match=r"^output y\[1\] = inf is not finite"):
        d.get("y[1]")  # again: never a stale value
    assert d.get("y[2]") == [2.0]  # the finite ones are read as always
    with pytest.raises(ArithmeticError, match=r"^output y\[1\] = inf is not finite"):
        d.step(0.0, H)


def test_initialization_that_fails_refuses_steps_until_it_succeeds():
    d = Driver(Summer, start={"k[1]": -1.0})
    with pytest.raises(ValueError, match=r"summer parameter k\[1\] = -1.0 is not allowed: must be finite and > 0"):
        d.init()
    with pytest.raises(RuntimeError, match=r"doStep is refused before fmi2ExitInitializationMode has succeeded"):
        d.step(0.0, H)
    d = Driver(Summer, start={"k[1]": -1.0})
    with pytest.raises(ValueError):
        d.init()
    d.slave.set_real([d.vr["k[1]"]], [3.0])
    d.init()
    d.set(u_1=1.0, u_2=1.0)
    assert d.get("y[1]") == [3.0] and d.step(0.0, H)


def test_the_start_time_sets_the_sample_grid():
    d = Driver(Summer, stop=None)
    d.slave.setup_experiment(0.25, None, None)
    d.init()
    d.set(u_1=1.0, u_2=1.0)
    assert d.step(0.25, H) and d.block.t == 0.25 + 1 * H
    with pytest.raises(ValueError, match=r"is not the FMU's current time"):
        d.step(2 * H, H)
