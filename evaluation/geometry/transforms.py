"""Rigid transforms and rotations: the one geometry layer every package uses.

Conventions: R (..., 3, 3) rotation matrices, t (..., 3) translations in mm, T (..., 4, 4)
homogeneous rigid transforms with ``x' = R x + t`` (BOP's ``cam_R_m2c``/``cam_t_m2c``
maps model to camera); angles in rad.
"""

from __future__ import annotations

import numpy as np


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 4, 4) rigid transforms from R (..., 3, 3) and t (..., 3) mm."""
    R, t = np.asarray(R, float), np.asarray(t, float)
    T = np.zeros(np.broadcast_shapes(R.shape[:-2], t.shape[:-1]) + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverses of rigid transforms (..., 4, 4): [R^T, -R^T t]."""
    T = np.asarray(T, float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def axis_angle_to_matrix(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotations about ``axis`` (3,) (normalized here) by ``angles`` (n,) rad -> (n, 3, 3)
    (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    th = np.asarray(angles, dtype=np.float64).reshape(-1)
    c, s = np.cos(th), np.sin(th)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return (c[:, None, None] * np.eye(3) + s[:, None, None] * K
            + (1.0 - c)[:, None, None] * np.outer(a, a))


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angles (rad, in [0, pi]) of rotations (..., 3, 3)."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose of an OpenCV camera at ``eye`` looking at ``target``.

    OpenCV axes: z along the line of sight (from ``eye`` towards ``target``), x to the
    right of the image, y down the image, so that the world ``up`` points up in the image.
    When the line of sight is parallel to ``up`` (looking straight down or up), x is taken
    perpendicular to the line of sight and the world y axis instead.

    Args:
        eye: (3,) camera centre in the world frame, mm.
        target: (3,) point looked at, world frame, mm.
        up: (3,) world direction that points up in the image (default world z).

    Returns:
        (4, 4) ``T_world_cam`` (maps camera to world coordinates: rotation columns are the
        camera's x, y, z axes in the world frame, translation ``eye``). The world-to-camera
        transform (BOP's ``cam_R_w2c``/``cam_t_w2c``) is its ``inv_T``.
    """
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:  # looking straight down or up
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x = x / np.linalg.norm(x)
    return make_T(np.stack([x, np.cross(z, x), z], axis=1), eye)
