"""The scan planner and hand-eye transform (robot.scan), used by datagen scan and slam simulate."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation.geometry.transforms import inv_T
from robot import kinematics as K
from robot.scan import hand_eye, plan_scan

TARGET = np.array([500.0, 0.0, 30.0])


def test_hand_eye_is_the_camera_in_the_flange_frame():
    T = hand_eye((1.0, 2.0, 3.0))
    assert np.array_equal(T[:3, :3], np.eye(3)) and np.array_equal(T[:3, 3], [1.0, 2.0, 3.0])
    T = hand_eye((0.0, 0.0, 0.0), (0.0, 0.0, 90.0))  # camera x along the flange y
    assert np.allclose(T[:3, 0], [0.0, 1.0, 0.0])


@pytest.mark.parametrize("random_direction", [False, True])
def test_scan_cameras_look_at_the_target_without_flips(random_direction):
    T_fc = hand_eye((0.0, 60.0, 50.0), (5.0, -3.0, 90.0))
    q = plan_scan(np.random.default_rng(0), TARGET, 10, T_fc, random_direction=random_direction)
    assert q.shape == (10, 7) and all(K.within_limits(qi) for qi in q)
    assert np.abs(np.diff(q, axis=0)).max() <= 1.2
    T_wc = K.camera_pose(q[[0, -1]], T_fc)  # the first and last frames are viewpoints
    for T in T_wc:
        x_cam = inv_T(T)[:3, :3] @ (TARGET - T[:3, 3])
        assert np.linalg.norm(x_cam[:2]) < 1e-3 * x_cam[2] and 350 - 1 < x_cam[2] < 550 + 1


def test_unreachable_target_names_the_hint():
    with pytest.raises(RuntimeError, match="no reachable viewpoint 0 .* tries: move closer"):
        plan_scan(np.random.default_rng(0), np.array([3000.0, 0.0, 0.0]), 4, hand_eye(), tries=2,
                  hint="move closer")
