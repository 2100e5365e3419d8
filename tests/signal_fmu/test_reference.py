"""The reference trajectories of the two simulations, against closed forms."""
import math

import numpy as np
import pytest

from fmu_support.paramspec import ParameterError
from signal_fmu.reference import SineReference, TriangleReference


def test_sine_is_the_papers_simulation_one():
    t = np.linspace(0.0, 20.0, 20001)
    r = SineReference().evaluate(t)
    for j in (0, 1):
        np.testing.assert_allclose(r[:, j], np.sin(math.pi * t / 6) + np.sin(math.pi * t / 8), rtol=0, atol=1e-14)
    # section 4.2: qd(0) = 0 and dqd(0) = 7 pi / 24 rad/s
    assert r[0, 0] == 0.0 and r[0, 2] == pytest.approx(7 * math.pi / 24, rel=1e-15)
    # the derivatives are the derivatives: central differences, O(dt^2)
    dt = t[1] - t[0]
    for col, dcol in ((0, 2), (2, 4)):
        fd = (r[2:, col] - r[:-2, col]) / (2 * dt)
        np.testing.assert_allclose(fd, r[1:-1, dcol], rtol=0, atol=1e-6)


def test_triangle_default_shape():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 7.0, 8.0, 10.0])
    r = TriangleReference().evaluate(t)
    np.testing.assert_allclose(r[:, 0], [0.0, 0.5, 1.0, 0.5, 0.0, -1.0, -0.5, 0.0, 1.0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r[:, 0], r[:, 1])  # the same on both joints
    # rising from 0, slope +-4 A / P = +-0.5 rad/s, ddqd = 0 between corners
    np.testing.assert_array_equal(r[[0, 1, 6, 7], 2], [0.5, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(r[[3, 4], 2], [-0.5, -0.5])
    assert np.all(r[:, 4:] == 0.0)


def test_triangle_parameters_shape_it():
    ref = TriangleReference(amplitude=(2.0, 0.5), period=(4.0, 8.0), offset=(0.1, -0.2), phase=(0.25, 0.0))
    r = ref.evaluate(np.array([0.0, 1.0, 2.0]))
    # joint 1 starts at the peak (phase 1/4): offset + amplitude, then falls at 4 A / P = 2 rad/s
    np.testing.assert_allclose(r[:, 0], [2.1, 0.1, -1.9], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r[:, 2], [-2.0, -2.0, 2.0])
    np.testing.assert_allclose(r[:, 1], [-0.2, 0.05, 0.3], rtol=0, atol=1e-12)


@pytest.mark.parametrize("cls, kwargs, pattern", [
    (TriangleReference, {"period": (0.0, 8.0)}, r"reference parameter period\[1\] = 0.0 is not allowed"),
    (TriangleReference, {"amplitude": (1.0, -1.0)}, r"reference parameter amplitude\[2\] = -1.0 is not allowed"),
    (SineReference, {"omega_1": (math.inf, 1.0)}, r"reference parameter omega_1\[1\] = inf is not allowed"),
])
def test_bad_reference_parameters_are_named(cls, kwargs, pattern):
    with pytest.raises(ParameterError, match=pattern):
        cls(**kwargs)
