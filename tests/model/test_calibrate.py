"""sigma_o calibration (model/calibrate.py): its candidate thresholds and its pose criterion
against hand values; the calibration run itself is tested through training in test_online.py."""

from __future__ import annotations

import itertools

import numpy as np

from model.calibrate import candidates, pose_correct


def test_calibration_candidates_and_the_pose_criterion():
    c = candidates(np.arange(1.0, 101.0))
    assert c[-1] == float("inf") and all(a < b for a, b in itertools.pairwise(c))
    assert 100.0 < c[-2] < 100.001  # the largest sigma itself is valid at the top quantile
    pts = np.random.default_rng(0).normal(size=(50, 3)) * 30
    R, t = np.eye(3), np.array([0.0, 0.0, 500.0])
    # ADD of a pure translation is its length: 0.09 d passes, 0.11 d does not (d = 100 mm)
    assert pose_correct(R, t + [9.0, 0, 0], R, t, pts, 100.0, symmetric=False)
    assert not pose_correct(R, t + [0, 11.0, 0], R, t, pts, 100.0, symmetric=False)
