"""The rotation-axis primitive of PrimA6D / PrimA6D++ and its keypoints.

Geometry in primitive units u = 0.5 * diameter / sqrt(120^2 + 30^2 + 30^2) (so the
one-axis primitive, 120 x 30 x 30 u, has half the object's diameter): a cube
[-15, 15]^3 u at the model origin and, for axis a in (x, y, z), a bar from 15 u to
105 u along a with a [-15, 15]^2 u cross-section.

Keypoints: 14 per axis, in this order: 0 the cube centre; 1-8 the cube corners
(+-15, +-15, +-15) u in the order of itertools.product((-1, 1), repeat=3) over
(x, y, z); 9 the bar-tip centre (105 u on the axis); 10-13 the tip-face corners
(105 u on the axis, +-15 u on the other two axes, in increasing axis order, the
same product order). Keypoints 0-8 are shared by the three axes.

Algorithm 1 of PrimA6D++ (uncertainty-based keypoint selection): an axis is valid
when its sigma < sigma_o; the 5 axis keypoints (9-13) of each valid axis are kept and
the 9 shared ones are averaged over the valid axes; no valid axis, no estimate.
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np

CUBE, TIP = 15.0, 105.0  # u: cube half-size, bar end (= tip face)
N_KEYPOINTS = 14  # per axis image, in the order of the module docstring
#: PrimA6D++'s default validity threshold: an axis is valid when its sigma < SIGMA_O (paper: 0.4).
SIGMA_O = 0.4
#: PrimA6D++'s default ICP gate: refine with ICP only when ||sigma_valid|| < SIGMA_ICP (paper: 0.4).
SIGMA_ICP = 0.4
N_SHARED = 9
COLORS = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)  # x, y, z bars
CUBE_COLOR = np.array([255, 255, 255], np.uint8)


def unit(diameter: float) -> float:
    """Primitive unit u in mm for an object of ``diameter`` mm."""
    return 0.5 * diameter / math.sqrt(120.0 ** 2 + 30.0 ** 2 + 30.0 ** 2)


def keypoints_3d(diameter: float) -> np.ndarray:
    """Keypoints of the x, y and z primitives in the model frame.

    Args:
        diameter: object diameter, mm.

    Returns:
        (3, 14, 3) keypoints per axis (x, y, z), in the order of the module docstring, mm.
    """
    u = unit(diameter)
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=3))) * CUBE
    out = np.zeros((3, N_KEYPOINTS, 3))
    for a in range(3):
        others = [i for i in range(3) if i != a]
        out[a, 1:9] = corners
        out[a, 9, a] = TIP
        for k, (s0, s1) in enumerate(itertools.product((-1.0, 1.0), repeat=2)):
            out[a, 10 + k, a] = TIP
            out[a, 10 + k, others[0]] = s0 * CUBE
            out[a, 10 + k, others[1]] = s1 * CUBE
    return out * u


def boxes(diameter: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The primitive's axis-aligned boxes in the model frame.

    Args:
        diameter: object diameter, mm.

    Returns:
        [cube, x bar, y bar, z bar], each (min (3,), max (3,)) in mm.
    """
    u = unit(diameter)
    out = [(np.full(3, -CUBE * u), np.full(3, CUBE * u))]
    for a in range(3):
        lo, hi = np.full(3, -CUBE * u), np.full(3, CUBE * u)
        lo[a], hi[a] = CUBE * u, TIP * u
        out.append((lo, hi))
    return out


def select_keypoints(keypoints_2d: np.ndarray, sigma: np.ndarray, sigma_o: float, diameter: float
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """Algorithm 1: 2D-3D correspondences from the valid axes.

    Args:
        keypoints_2d: (3, 14, 2) predicted keypoints, px.
        sigma: (3,) per-axis sigma; an axis is valid when sigma < sigma_o.
        sigma_o: validity threshold.
        diameter: object diameter, mm.

    Returns:
        (pts_2d (m, 2) px, pts_3d (m, 3) mm) with m = 9 + 5 x (valid axes), or None
        when no axis is valid.
    """
    valid = np.asarray(sigma) < sigma_o
    if not valid.any():
        return None
    kp3 = keypoints_3d(diameter)
    kp2 = np.asarray(keypoints_2d, np.float64)
    p2 = [kp2[valid, :N_SHARED].mean(axis=0)]
    p3 = [kp3[0, :N_SHARED]]
    for a in np.flatnonzero(valid):
        p2.append(kp2[a, N_SHARED:])
        p3.append(kp3[a, N_SHARED:])
    return np.concatenate(p2), np.concatenate(p3)


def solve_pnp(pts_2d: np.ndarray, pts_3d: np.ndarray, K: np.ndarray, reproj_px: float = 4.0
              ) -> tuple[np.ndarray, np.ndarray] | None:
    """Pose from 2D-3D correspondences: EPnP in RANSAC, then Levenberg-Marquardt
    refinement on the inliers.

    Args:
        pts_2d: (m, 2) image points, px.
        pts_3d: (m, 3) model points, mm.
        K: (3, 3) intrinsic matrix.
        reproj_px: RANSAC inlier threshold, px.

    Returns:
        (R (3, 3), t (3,) mm), model to camera; None when it fails (fewer than 4 points
        or inliers, or the object behind the camera).
    """
    p2 = np.ascontiguousarray(pts_2d, np.float64).reshape(-1, 1, 2)
    p3 = np.ascontiguousarray(pts_3d, np.float64).reshape(-1, 1, 3)
    if len(p2) < 4:
        return None
    ok, rvec, tvec, inl = cv2.solvePnPRansac(p3, p2, np.asarray(K, np.float64), None, flags=cv2.SOLVEPNP_EPNP,
                                             reprojectionError=reproj_px, iterationsCount=100)
    if not ok or inl is None or len(inl) < 4:
        return None
    idx = inl.ravel()
    rvec, tvec = cv2.solvePnPRefineLM(p3[idx], p2[idx], np.asarray(K, np.float64), None, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.ravel()
    if t[2] <= 0 or not np.all(np.isfinite(t)):
        return None
    return R, t
