"""The geometry layer: rigid transforms and rotations, checked by properties that must hold."""

from __future__ import annotations

import numpy as np

from evaluation.geometry.transforms import (
    axis_angle_to_matrix,
    inv_T,
    look_at,
    make_T,
    rotation_angle,
)


def test_rigid_transforms_compose_to_the_identity():
    rng = np.random.default_rng(4)
    R = np.stack([axis_angle_to_matrix(rng.normal(size=3), [a])[0] for a in rng.uniform(0, np.pi, 5)])
    t = rng.normal(0, 100, (5, 3))
    T = make_T(R, t)
    assert T.shape == (5, 4, 4) and np.array_equal(T[:, 3], np.tile([0, 0, 0, 1.0], (5, 1)))
    assert np.allclose(inv_T(T) @ T, np.eye(4), atol=1e-12)
    x = rng.normal(size=3)
    assert np.allclose(T[0, :3, :3] @ x + T[0, :3, 3], R[0] @ x + t[0])
    # rotation_angle inverts axis_angle_to_matrix on [0, pi]
    angles = np.array([0.0, 0.3, 1.7, np.pi])
    assert np.allclose(rotation_angle(axis_angle_to_matrix([1.0, 2.0, -0.5], angles)), angles, atol=1e-7)


def test_look_at_is_the_camera_to_world_pose_of_an_opencv_camera():
    rng = np.random.default_rng(5)
    for _ in range(20):
        eye, target = rng.normal(0, 500, 3), rng.normal(0, 50, 3)
        T = look_at(eye, target)
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        assert np.array_equal(T[:3, 3], eye) and np.array_equal(T[3], [0, 0, 0, 1.0])
        x_cam = inv_T(T)[:3, :3] @ (target - eye)  # the target in camera coordinates
        assert np.allclose(x_cam[:2], 0, atol=1e-9) and x_cam[2] > 0  # on the axis, in front
        assert np.isclose(R[2, 0], 0, atol=1e-12)  # image x is level (perpendicular to up)
        assert R[2, 1] <= 0  # image y points down: world up is up in the image
    T = look_at(np.array([0.0, 0.0, 500.0]), np.zeros(3))  # straight down: x from the world y axis
    assert np.allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]))
