"""The geometry layer: rigid transforms and rotations, checked by properties that must hold."""

from __future__ import annotations

import numpy as np

from evaluation.geometry.transforms import axis_angle_to_matrix, inv_T, make_T, rotation_angle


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
