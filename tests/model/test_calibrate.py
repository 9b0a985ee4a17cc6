"""sigma_o calibration (model/calibrate.py): its candidate thresholds and its pose criterion
(BOP19's MSSD and MSPD threshold fractions) against hand values; the calibration run itself is tested through training in test_online.py."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from model.calibrate import candidates, pose_score


def test_calibration_candidates_and_the_pose_criterion():
    c = candidates(np.arange(1.0, 101.0))
    assert c[-1] == float("inf") and all(a < b for a, b in itertools.pairwise(c))
    assert 100.0 < c[-2] < 100.001  # the largest sigma itself is valid at the top quantile
    # a pure translation of 12 mm along x, model points in the plane z = 0 at depth 500 mm:
    # MSSD = 12 mm (passes 15..50 of 5..50 mm, d = 100 mm: 8 of 10); every point moves
    # f dx / z = 500 x 12 / 500 = 12 px (passes 15..50 px: 8 of 10), or 24 px after the
    # 640 / 320 scaling of a 320 px wide image (passes 25..50: 6 of 10)
    g = np.random.default_rng(0)
    pts = np.c_[g.uniform(-40, 40, (50, 2)), np.zeros(50)]
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    R, t = np.eye(3), np.array([0.0, 0.0, 500.0])
    sym = (np.eye(3)[None], np.zeros((1, 3)))
    assert pose_score(R, t + [12.0, 0, 0], R, t, K, pts, pts, *sym, 100.0, 640) == pytest.approx((0.8, 0.8))
    assert pose_score(R, t + [12.0, 0, 0], R, t, K, pts, pts, *sym, 100.0, 320) == pytest.approx((0.8, 0.6))
    # beyond a diameter, no MSSD threshold passes (BOP's shortcut)
    assert pose_score(R, t + [0, 0, 100.0], R, t, K, pts, pts, *sym, 100.0, 640)[0] == 0.0
