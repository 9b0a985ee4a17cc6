"""Pose refinement against depth: point-to-plane ICP (mm, rad).

The observed points (depth inside the object's mask, back-projected) are matched to their
nearest neighbours on the part of the model surface that faces the camera at the current
pose, and the plane distance along the model normal is minimized (Chen & Medioni).
Matching scene to model, not the reverse, and only to front-facing samples, keeps the
hidden back of the model out of the cost: every observed point has a true match.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class IcpResult:
    """Refined pose (R (3, 3), t (3,) mm, model to camera), the RMS point-to-plane
    distance of the inliers (mm), their fraction, and the iterations run."""

    R: np.ndarray
    t: np.ndarray
    rmse: float
    inlier_fraction: float
    iterations: int
    converged: bool


def backproject(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Back-project the pixels with depth > 0 to camera-frame points.

    Pixel (x, y) is the ray through (x + 0.5, y + 0.5), as the project's renderer samples
    it.

    Args:
        depth: (H, W) z-depth, mm.
        K: (3, 3) intrinsic matrix, px.
        mask: (H, W) bool; only its pixels are used (None: all).

    Returns:
        (N, 3) points, mm.
    """
    valid = depth > 0
    if mask is not None:
        valid &= mask
    y, x = np.nonzero(valid)
    z = depth[y, x].astype(np.float64)
    K = np.asarray(K, np.float64)
    v = (y + 0.5 - K[1, 2]) / K[1, 1]
    u = (x + 0.5 - K[0, 2] - K[0, 1] * v) / K[0, 0]
    return np.column_stack([u * z, v * z, z])


def sample_surface(mesh: trimesh.Trimesh, n: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples of a mesh, uniform by area and deterministic.

    Args:
        mesh: the model, mm.
        n: the number of samples.
        seed: the sampling seed.

    Returns:
        (points (n, 3) mm, unit normals (n, 3)).
    """
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts, np.float64), np.asarray(mesh.face_normals[face], np.float64)


class ModelSurface:
    """A model's sampled surface (points (n, 3) mm, unit normals (n, 3)), sampled once per
    model and reused for every estimate."""

    def __init__(self, points: np.ndarray, normals: np.ndarray) -> None:
        self.points, self.normals = np.asarray(points, np.float64), np.asarray(normals, np.float64)

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, n: int = 4000, seed: int = 0) -> ModelSurface:
        return cls(*sample_surface(mesh, n, seed))


def front_facing(surface: ModelSurface, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The samples whose normal faces the camera at a pose.

    Args:
        surface: the model's samples.
        R: (3, 3) model-to-camera rotation.
        t: (3,) model-to-camera translation, mm.

    Returns:
        (n,) bool.
    """
    eye = -np.asarray(R, np.float64).T @ np.asarray(t, np.float64).reshape(3)  # camera centre, model frame
    return np.einsum("ij,ij->i", surface.normals, eye - surface.points) > 0


def align_centroids(observed: np.ndarray, surface: ModelSurface, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A translation that moves the centroid of the model surface facing the camera onto
    the centroid of the observed points: a start for :func:`icp` when the initial
    translation is farther off than its match gate (a poor single-view estimate). The
    centroid of a partly occluded view is biased by up to the object's radius; ICP removes
    that within its gate.

    Args:
        observed: (N, 3) camera-frame points, mm.
        surface: the model's samples.
        R: (3, 3) model-to-camera rotation.
        t: (3,) model-to-camera translation, mm.

    Returns:
        (3,) translation, mm.
    """
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64).reshape(3)
    front = front_facing(surface, R, t)
    pts = surface.points[front] if front.any() else surface.points
    return t + np.asarray(observed, np.float64).mean(0) - (pts @ R.T + t).mean(0)


def icp(observed: np.ndarray, surface: ModelSurface, R: np.ndarray, t: np.ndarray,
        max_distance: float, iterations: int = 30, tol: float = 1e-4) -> IcpResult:
    """Point-to-plane ICP from an initial pose.

    Args:
        observed: (N, 3) camera-frame points, mm.
        surface: the model's samples.
        R: (3, 3) initial model-to-camera rotation.
        t: (3,) initial model-to-camera translation, mm.
        max_distance: match gate of the first iteration, mm (farther matches are
            outliers); afterwards the gate shrinks to 3x the median match distance (never
            below 1% of it).
        iterations: the most iterations.
        tol: stop when the update is below it (rad and mm / 100).

    Returns:
        The refined pose, the inliers' RMS point-to-plane distance, their fraction and
        the iterations run.
    """
    R = np.asarray(R, np.float64).copy()
    t = np.asarray(t, np.float64).reshape(3).copy()
    obs = np.asarray(observed, np.float64)
    if len(obs) < 6:
        return IcpResult(R, t, float("inf"), 0.0, 0, False)
    gate = float(max_distance)
    rmse, frac, converged, it = float("inf"), 0.0, False, 0
    for it in range(1, iterations + 1):
        pm = (obs - t) @ R  # observed points in the model frame
        front = front_facing(surface, R, t)  # only the surface facing the camera can be seen
        if front.sum() < 6:
            break
        pts, nrm = surface.points[front], surface.normals[front]
        d, idx = cKDTree(pts).query(pm, distance_upper_bound=gate)
        inl = np.isfinite(d)
        if inl.sum() < 6:
            break
        p, q, n = pm[inl], pts[idx[inl]], nrm[idx[inl]]
        r = np.einsum("ij,ij->i", p - q, n)
        A = np.hstack([np.cross(p, n), n])  # d r / d [w, v] for p -> p + w x p + v
        x, *_ = np.linalg.lstsq(A, -r, rcond=None)
        # Apply the model-frame correction to the observed points: p' = dR p + dt, i.e.
        # T_c2m' = dT T_c2m, so T_m2c' = T_m2c dT^-1.
        dR = Rotation.from_rotvec(x[:3]).as_matrix()
        dt = x[3:]
        R_new = R @ dR.T
        t_new = t - R_new @ dt
        R, t = R_new, t_new
        rmse = float(np.sqrt(np.mean(r ** 2)))
        frac = float(inl.mean())
        gate = max(3.0 * float(np.median(d[inl])), 0.01 * max_distance)
        gate = min(gate, max_distance)
        if np.linalg.norm(x[:3]) < tol and np.linalg.norm(dt) < 100 * tol:
            converged = True
            break
    return IcpResult(R, t, rmse, frac, it, converged)
