"""The arm the animation draws is the plant's: its joint positions give the plant's mass matrix (eq. 29, point
masses at the link ends) as the kinetic energy's Hessian and its gravity torque (eq. 31) as the potential's
gradient; the frames are taken at i speed / fps."""
from __future__ import annotations

import numpy as np
import pytest

from master.errors import ConfigError
from master.results.animation import arm_points, check_target, frame_rows
from plant_fmu.dynamics import CablePlantModel
from plant_fmu.params import PlantParams

PARAMS = PlantParams(m1=1.3, m2=0.7, l1=1.1, l2=0.6)
MODEL = CablePlantModel(PARAMS)


def _positions(q: np.ndarray) -> np.ndarray:
    """[x1, y1, x2, y2] of the elbow and the end effector."""
    return np.array(arm_points(q[0], q[1], PARAMS.l1, PARAMS.l2), dtype=float)


def _jacobian(q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    return np.column_stack([(_positions(q + eps * e) - _positions(q - eps * e)) / (2 * eps) for e in np.eye(2)])


@pytest.mark.parametrize("q", [(-0.087, -0.087), (0.4, 1.3), (2.5, -2.0), (-1.2, 3.0)])
def test_the_mass_matrix_of_point_masses_at_the_drawn_joints_is_eq_29(q):
    J = _jacobian(np.array(q))
    m = PARAMS.m1 * J[:2].T @ J[:2] + PARAMS.m2 * J[2:].T @ J[2:]
    m11, m12, m22 = MODEL.mass_matrix(q[1])
    assert m == pytest.approx(np.array([[m11, m12], [m12, m22]]), rel=1e-8, abs=1e-9)


@pytest.mark.parametrize("q", [(-0.087, -0.087), (0.4, 1.3), (2.5, -2.0), (-1.2, 3.0)])
def test_gravity_along_minus_y_at_the_drawn_joints_gives_eq_31(q):
    def potential(qq: np.ndarray) -> float:
        _, y1, _, y2 = _positions(qq)
        return PARAMS.g * (PARAMS.m1 * y1 + PARAMS.m2 * y2)

    eps = 1e-6
    grad = [(potential(np.array(q) + eps * e) - potential(np.array(q) - eps * e)) / (2 * eps) for e in np.eye(2)]
    assert grad == pytest.approx(MODEL.gravity(*q), rel=1e-7, abs=1e-9)


def test_q_zero_is_the_arm_stretched_along_x():
    assert np.allclose(_positions(np.zeros(2)), [PARAMS.l1, 0.0, PARAMS.l1 + PARAMS.l2, 0.0])
    assert np.allclose(_positions(np.array([np.pi / 2, 0.0])), [0.0, PARAMS.l1, 0.0, PARAMS.l1 + PARAMS.l2])


def test_frames_at_i_speed_over_fps_show_the_last_row_at_or_before_them():
    t = np.arange(1001) * 1e-3  # 1 s at 1 ms
    rows = frame_rows(t, 1.0, 20)
    assert len(rows) == 21 and np.array_equal(rows, np.arange(21) * 50)
    assert np.array_equal(frame_rows(t, 2.0, 10), np.arange(6) * 200)
    thinned = np.arange(0, 1.001, 0.03)  # rows every 30 ms: each frame shows the row before it
    assert np.array_equal(thinned[frame_rows(thinned, 1.0, 20)][:4], [0.0, 0.03, 0.09, 0.15])
    uneven = np.arange(1031) * 1e-3  # 1.03 s: the last frame shows the last row
    assert frame_rows(uneven, 1.0, 20)[-1] == 1030


@pytest.mark.parametrize("name, message", [("arm.png", "give a .gif or an .mp4 file")])
def test_an_animation_is_a_gif_or_an_mp4(tmp_path, name, message):
    with pytest.raises(ConfigError, match=message):
        check_target(tmp_path / name)
