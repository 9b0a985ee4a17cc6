"""Primitive keypoints (DESIGN.md geometry), Algorithm 1 and PnP."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evaluation.geometry import primitive as P
from evaluation.geometry.transforms import axis_angle_to_matrix

K = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])


def test_unit_and_extent():
    d = 150.0
    u = P.unit(d)
    assert u == pytest.approx(75.0 / math.sqrt(120 ** 2 + 30 ** 2 + 30 ** 2))
    kp = P.keypoints_3d(d)
    # one-axis primitive: from the cube's back corners (-15 u) to the tip-face corners (105 u)
    # spans 120 x 30 x 30 u, whose diagonal is half the object's diameter
    ext = np.ptp(kp[0], axis=0)
    assert ext == pytest.approx([120 * u, 30 * u, 30 * u])
    assert np.linalg.norm(ext) == pytest.approx(d / 2)


def test_keypoint_order():
    u = P.unit(100.0)
    kp = P.keypoints_3d(100.0) / u
    assert kp[1, 0].tolist() == [0, 0, 0]
    assert kp[0, 1].tolist() == [-15, -15, -15] and kp[0, 8].tolist() == [15, 15, 15]
    assert kp[0, 2].tolist() == [-15, -15, 15]  # product order over (x, y, z)
    assert kp[2, 9].tolist() == [0, 0, 105]
    assert kp[1, 10].tolist() == [-15, 105, -15] and kp[1, 13].tolist() == [15, 105, 15]
    assert np.array_equal(kp[0, :9], kp[2, :9])  # shared keypoints


def _project(R, t, pts):
    p = (pts @ R.T + t) @ K.T
    return p[..., :2] / p[..., 2:]


def test_algorithm1_selection():
    kp2 = np.arange(84, dtype=float).reshape(3, 14, 2)
    assert P.select_keypoints(kp2, np.array([0.5, 0.6, 0.9]), 0.4, 100.0) is None
    p2, p3 = P.select_keypoints(kp2, np.array([0.1, 0.5, 0.2]), 0.4, 100.0)
    assert p2.shape == (9 + 5 + 5, 2) and p3.shape == (19, 3)
    assert np.array_equal(p2[:9], (kp2[0, :9] + kp2[2, :9]) / 2)  # shared, averaged over x and z
    assert np.array_equal(p2[9:14], kp2[0, 9:]) and np.array_equal(p2[14:], kp2[2, 9:])
    assert np.array_equal(p3[14:], P.keypoints_3d(100.0)[2, 9:])


def test_pnp_recovers_the_pose_from_exact_keypoints():
    R = axis_angle_to_matrix(np.array([0.3, -1.0, 0.4]), np.array([0.8]))[0]
    t = np.array([40.0, -25.0, 900.0])
    kp2 = _project(R, t, P.keypoints_3d(120.0))
    p2, p3 = P.select_keypoints(kp2, np.array([0.1, 0.1, 0.1]), 0.4, 120.0)
    R_e, t_e = P.solve_pnp(p2, p3, K)
    assert R_e == pytest.approx(R, abs=1e-6) and t_e == pytest.approx(t, abs=1e-3)


def test_boxes_match_keypoints():
    b = P.boxes(100.0)
    kp = P.keypoints_3d(100.0)
    lo, hi = b[3]  # z bar
    assert hi[2] == pytest.approx(kp[2, 9, 2]) and lo[2] == pytest.approx(kp[2, 1, 2] * -1)


@pytest.mark.parametrize("valid", [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)])
def test_algorithm1_every_validity_pattern(valid):
    """No, one, two or three valid axes: 9 shared keypoints averaged over the valid axes,
    then the 5 axis keypoints of each valid axis in x, y, z order."""
    rng = np.random.default_rng(3)
    kp2 = rng.uniform(0, 640, (3, 14, 2))
    sigma = np.where(np.array(valid, bool), 0.39, 0.41)  # just below / above sigma_o
    out = P.select_keypoints(kp2, sigma, 0.4, 80.0)
    axes = [a for a in range(3) if valid[a]]
    if not axes:
        assert out is None
        return
    p2, p3 = out
    assert p2.shape == (9 + 5 * len(axes), 2) and p3.shape == (9 + 5 * len(axes), 3)
    shared = sum(kp2[a, :9] for a in axes) / len(axes)
    assert p2[:9] == pytest.approx(shared, abs=1e-12)
    kp3 = P.keypoints_3d(80.0)
    assert np.array_equal(p3[:9], kp3[0, :9])
    for j, a in enumerate(axes):
        assert np.array_equal(p2[9 + 5 * j: 14 + 5 * j], kp2[a, 9:])
        assert np.array_equal(p3[9 + 5 * j: 14 + 5 * j], kp3[a, 9:])


def _crlb_translation_sd(R, t, pts, sigma_px):
    """First-order (Cramer-Rao) standard deviation of t from i.i.d. Gaussian pixel noise:
    cov = sigma^2 (J^T J)^-1, J the numerical Jacobian of the projections w.r.t. the
    6 pose parameters (rotation vector applied on the left, translation)."""
    from scipy.spatial.transform import Rotation

    def proj(x):
        Rx = Rotation.from_rotvec(x[:3]).as_matrix() @ R
        return _project(Rx, t + x[3:], pts).ravel()

    eps = 1e-6
    J = np.stack([(proj(e * eps) - proj(-e * eps)) / (2 * eps) for e in np.eye(6)], axis=1)
    cov = sigma_px ** 2 * np.linalg.inv(J.T @ J)
    return np.sqrt(np.diag(cov)[3:])


def test_pnp_noise_follows_the_cramer_rao_bound():
    """With 0.5 px noise on all 24 keypoints (three valid axes), the spread of PnP's
    translation error matches the first-order bound sigma^2 (J^T J)^-1 per axis."""
    R = axis_angle_to_matrix(np.array([0.2, 1.0, -0.3]), np.array([0.6]))[0]
    t = np.array([-30.0, 20.0, 700.0])
    d, sigma_px = 100.0, 0.5
    p3_all = P.select_keypoints(np.zeros((3, 14, 2)), np.full(3, 0.1), 0.4, d)[1]
    clean = _project(R, t, p3_all)
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(300):
        est = P.solve_pnp(clean + rng.normal(0, sigma_px, clean.shape), p3_all, K, reproj_px=8.0)
        assert est is not None
        errs.append(est[1] - t)
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    bound = _crlb_translation_sd(R, t, p3_all, sigma_px)
    # 300 trials estimate an SD to about +-4 % (1 / sqrt(2 n)); PnP is efficient at this noise.
    assert np.all(rms < 1.25 * bound) and np.all(rms > 0.8 * bound), (rms, bound)
