"""TDE buffer semantics, on the buffer alone (no FMU)."""
import copy

import pytest

from signal_fmu.tde_buffer import TdeBuffer


def feed(buf, n_steps, h):
    """Push synthetic dq_k = (k^2, -3k) and tau_k = (10k + 1, -k); return the delayed values per k."""
    out = []
    for k in range(n_steps):
        buf.push_dq(k, float(k * k), float(-3 * k))
        out.append(buf.delayed(k))
        buf.push_tau(k, 10.0 * k + 1.0, -float(k))
    return out


@pytest.mark.parametrize("n", [1, 3])
def test_delayed_values_are_exact(n):
    h = 1e-3
    got = feed(TdeBuffer(n, h), 12, h)
    for k, (t1, t2, a1, a2) in enumerate(got):
        j = k - n
        if j < 0:
            assert (t1, t2, a1, a2) == (0.0, 0.0, 0.0, 0.0)
            continue
        # tau applied over [t_j, t_j+1] and the backward difference of dq over the same interval
        assert (t1, t2) == (10.0 * j + 1.0, -float(j))
        assert a1 == (dq_of(j + 1)[0] - dq_of(j)[0]) / h
        assert a2 == (dq_of(j + 1)[1] - dq_of(j)[1]) / h


def dq_of(m):
    return float(m * m), float(-3 * m)


@pytest.mark.parametrize("n", [1, 3])
def test_delayed_with_is_push_dq_then_delayed_without_recording(n):
    """The TdeDelay FMU's read before doStep: bit for bit what push_dq + delayed give, and the buffer is unchanged."""
    buf = TdeBuffer(n, 1e-3)
    for k in range(12):
        dq = (0.1 * k * k - 0.3, -0.7 * k + 0.2)
        probe = copy.deepcopy(buf)
        probe.push_dq(k, *dq)
        before = copy.deepcopy(buf.__dict__)
        assert buf.delayed_with(k, *dq) == probe.delayed(k)
        assert buf.delayed_with(k, 5.0, -5.0) == buf.delayed_with(k, 5.0, -5.0)  # reading again changes nothing
        assert buf.__dict__ == before
        buf.push_dq(k, *dq)
        assert buf.delayed(k) == probe.delayed(k)
        buf.push_tau(k, 10.0 * k + 1.0, 5.0 - k)
    with pytest.raises(ValueError, match="in order"):
        buf.delayed_with(14, 0.0, 0.0)


def test_history_before_start_is_rest_at_initial_velocity():
    buf = TdeBuffer(2, 0.5)
    buf.push_dq(0, 4.0, 5.0)
    assert buf.delayed(0) == (0.0, 0.0, 0.0, 0.0)
    buf.push_tau(0, 1.0, 1.0)
    buf.push_dq(1, 6.0, 5.0)
    assert buf.delayed(1) == (0.0, 0.0, 0.0, 0.0)
    buf.push_tau(1, 2.0, 2.0)
    buf.push_dq(2, 7.0, 5.0)
    # k = 2, n = 2: interval [t_0, t_1]: tau_0 and (dq_1 - dq_0) / h
    assert buf.delayed(2) == (1.0, 1.0, (6.0 - 4.0) / 0.5, 0.0)


def test_memory_does_not_grow():
    buf = TdeBuffer(3, 1e-3)
    feed(buf, 10_000, 1e-3)
    assert len(buf._tau) == 4 and len(buf._dq) == 4


@pytest.mark.parametrize("n", [0, -1, 1.5, True])
def test_bad_delay_is_rejected(n):
    with pytest.raises(ValueError, match=r"tde-delay-steps = .* must be an integer >= 1"):
        TdeBuffer(n, 1e-3)


def test_out_of_order_dq_is_rejected():
    buf = TdeBuffer(1, 1e-3)
    buf.push_dq(0, 0.0, 0.0)
    with pytest.raises(ValueError, match="in order"):
        buf.push_dq(2, 0.0, 0.0)
