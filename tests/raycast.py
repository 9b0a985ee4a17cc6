"""The tests' one reference for rendered depth: ray casting through pixel centres.

Expected depths and silhouettes of the rasterizers (tests/evaluation/test_render.py) and
of the datagen labels (tests/datagen/test_render.py) come from here, never from a
rasterizer. Conventions are the renderers': OpenCV pinhole ``K`` (any fx, fy, cx, cy,
skew), pixel (x, y) samples the ray through (x + 0.5, y + 0.5), depth is camera z in mm,
0 where nothing is hit.
"""

from __future__ import annotations

import numpy as np
import trimesh


def pixel_rays(K: np.ndarray, w: int, h: int) -> np.ndarray:
    """(h, w, 3) camera rays K^-1 (x + 0.5, y + 0.5, 1) through the pixel centres (z = 1)."""
    x, y = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    return np.stack([x, y, np.ones_like(x)], -1) @ np.linalg.inv(K).T


def slab(d: np.ndarray, R, t, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Ray casting of the box [lo, hi] (model mm) at pose R, t, exactly (slab method).

    Args:
        d: (..., 3) ray directions with z = 1 (:func:`pixel_rays`).
        R, t: model-to-camera rotation (3, 3) and translation (3,) mm.
        lo, hi: (3,) box corners in model mm.

    Returns:
        (hit, z): whether each ray enters the box in front of the camera, and the camera z
        (mm) where it enters.
    """
    o = -np.asarray(R).T @ t  # camera centre in model coordinates
    dm = d @ np.asarray(R)  # ray directions in model coordinates (R^T d)
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (np.asarray(lo) - o) / dm, (np.asarray(hi) - o) / dm
    enter, leave = np.minimum(a, b).max(-1), np.maximum(a, b).min(-1)
    return (enter <= leave) & (enter > 0), enter  # the ray parameter is camera z (d_z = 1)


def cast_depth(mesh: trimesh.Trimesh, K: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(h, w) z-depth image (mm) of a camera-frame mesh by trimesh ray casting (first hit
    along each pixel ray), 0 where the ray misses."""
    h, w = shape
    d = pixel_rays(K, w, h).reshape(-1, 3)
    loc, idx, _ = mesh.ray.intersects_location(np.zeros_like(d), d, multiple_hits=False)
    z = np.zeros(h * w)
    z[idx] = loc[:, 2]
    return z.reshape(h, w)
