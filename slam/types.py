"""Inputs of the refinement: frames (camera poses from the robot) and their pose measurements.

Conventions: R (3, 3) and t (3,) mm of a measurement map model to camera (BOP
cam_R_m2c, cam_t_m2c); ``T_wc`` (4, 4) maps camera to world (the robot base);
covariances are in gtsam's Pose3 tangent space of the body frame, ordered
[rotation (rad); translation (mm)].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class PoseMeasurement:
    """One single-view pose estimate.

    Attributes:
        obj_id: object id.
        R: (3, 3) model-to-camera rotation.
        t: (3,) model-to-camera translation, mm.
        score: measurement score.
        sigma_norm: ||sigma_valid|| of PrimA6D++ (the factor covariance scale; inf = no
            valid axis).
        valid_axes: (3,) bool, or None.
        row: index in the results file (-1 if none).
        depth_refined: refined on the depth image (its translation sigma is isotropic;
            else ``objects.range_ratio`` stretches it along the line of sight).
    """

    obj_id: int
    R: np.ndarray
    t: np.ndarray
    score: float = 1.0
    sigma_norm: float = 1.0
    valid_axes: np.ndarray | None = None
    row: int = -1
    depth_refined: bool = False


@dataclass(frozen=True)
class Frame:
    """One image of a sequence.

    Attributes:
        im_id: image id.
        T_wc: (4, 4) measured camera-to-world pose (robot FK or scene_camera.json), mm.
        cov: (6, 6) covariance of T_wc in the camera frame, [rot (rad); trans (mm)].
        measurements: the image's single-view pose estimates (6D).
        time: seconds spent on the single-view estimates of this image (-1 = unknown).
    """

    im_id: int
    T_wc: np.ndarray
    cov: np.ndarray
    measurements: tuple[PoseMeasurement, ...] = field(default_factory=tuple)
    time: float = -1.0


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """The rotation closest to a matrix (SVD projection; BOP files are not exact).

    Args:
        R: (3, 3) near-rotation matrix.

    Returns:
        (3, 3) rotation matrix.
    """
    U, _, Vt = np.linalg.svd(np.asarray(R, float))
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
