"""Translation from the detection's box: the object's silhouette, at a given rotation, made
to fill the 2D box exactly (the tight-box constraint of Mousavian et al., "3D Bounding Box
Estimation Using Deep Learning and Geometry", CVPR 2017).

Why: PnP on the 42 primitive keypoints sets the depth from their spread, which spans about
half the object; on a CPU-trained network that spread errs by several percent and so does
the depth (docs/model.md, "The box fit"). The box spans the whole silhouette
and its edges are known to a pixel. With the rotation from PnP, the four edges give four
equations in the three unknowns of t.

Coordinates as in :mod:`model.crop`: pixel ``(x, y)`` covers ``[x, x + 1] x [y, y + 1]``.
A BOP box ``(x, y, w, h)`` (``w = x_max - x_min`` of the pixel indices, as bop_toolkit's
calc_2d_bbox) of a silhouette sampled at pixel centres spans ``[x, x + w + 1] x
[y, y + h + 1]`` on average. An edge on the image border is dropped (the silhouette may go
on beyond it); so is the box when fewer than three edges remain.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares

from evaluation.errors import project, transform

#: Default noise of a keypoint (px) and of a box edge (px) in :func:`refine_with_box`; their
#: ratio, not their size, sets the solution (docs/model.md, "The box fit").
KEYPOINT_PX, EDGE_PX = 4.0, 0.5


def box_edges(bbox_xywh: tuple[float, float, float, float] | np.ndarray) -> np.ndarray:
    """The continuous extent of a BOP box.

    Args:
        bbox_xywh: ``(x, y, w, h)``, px (BOP convention, ``w = x_max - x_min``).

    Returns:
        (4,) ``(left, top, right, bottom)``, px.
    """
    x, y, w, h = (float(v) for v in bbox_xywh)
    return np.array([x, y, x + w + 1.0, y + h + 1.0])


def box_translation(R: np.ndarray, t: np.ndarray, points: np.ndarray, K: np.ndarray,
                    bbox_xywh: tuple[float, float, float, float] | np.ndarray, image_size: tuple[int, int],
                    iterations: int = 20) -> np.ndarray | None:
    """The translation at which the projected model fills the box, at rotation ``R``.

    Gauss-Newton on the edges' residuals (the extreme projected point of each side against
    the box edge), from ``t``.

    Args:
        R: (3, 3) model-to-camera rotation.
        t: (3,) starting translation, mm (e.g. PnP's), in front of the camera.
        points: (n, 3) model points, mm; the convex hull's vertices suffice (the extremes
            of a projection are hull vertices).
        K: (3, 3) intrinsics, px.
        bbox_xywh: the detection's box (x, y, w, h), px.
        image_size: (width, height) of the image, px.

    Returns:
        (3,) translation, mm; None when fewer than three edges are inside the image, or the
        fit leaves the space in front of the camera.
    """
    edges = box_edges(bbox_xywh)
    return _fit_translation(R, t, points, K, edges, _inside(edges, image_size), iterations)


def _fit_translation(R: np.ndarray, t: np.ndarray, points: np.ndarray, K: np.ndarray, edges: np.ndarray,
                     use: np.ndarray, iterations: int = 20) -> np.ndarray | None:
    """:func:`box_translation` on the box's ``edges`` (4,) px, of which ``use`` (4,) bool count."""
    if use.sum() < 3:
        return None
    fx, fy = K[0, 0], K[1, 1]
    t = np.asarray(t, float).copy()
    rows = np.flatnonzero(use)
    for _ in range(iterations):
        X = transform(R, t, points)
        if np.any(X[:, 2] <= 0):
            return None
        uv = project(X, K)
        ext = (uv[:, 0].argmin(), uv[:, 1].argmin(), uv[:, 0].argmax(), uv[:, 1].argmax())
        r = np.empty(4)
        J = np.zeros((4, 3))
        for j, i in enumerate(ext):
            a = j % 2  # 0: a u edge (left/right), 1: a v edge (top/bottom)
            f, z = (fx, fy)[a], X[i, 2]
            r[j] = uv[i, a] - edges[j]
            J[j, a] = f / z
            J[j, 2] = -f * X[i, a] / z ** 2
        step = np.linalg.lstsq(J[rows], -r[rows], rcond=None)[0]
        t = t + step
        if np.abs(step).max() < 1e-4:
            break
    if not np.all(np.isfinite(t)) or np.any(transform(R, t, points)[:, 2] <= 0):
        return None
    return t


def _inside(edges: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    W, H = image_size
    return np.array([edges[0] > 0, edges[1] > 0, edges[2] < W, edges[3] < H])


def refine_with_box(R: np.ndarray, t: np.ndarray, pts_2d: np.ndarray, pts_3d: np.ndarray, K: np.ndarray,
                    points: np.ndarray, bbox_xywh: tuple[float, float, float, float] | np.ndarray,
                    image_size: tuple[int, int], keypoint_px: float = KEYPOINT_PX, edge_px: float = EDGE_PX
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """The pose that fits the keypoints and fills the box: least squares over rotation and
    translation of the keypoints' reprojection errors / ``keypoint_px`` and the box edges'
    errors / ``edge_px`` (edges on the image border left out), from the pose whose
    translation :func:`box_translation` fitted to the box at rotation ``R``.

    Args:
        R, t: (3, 3), (3,) mm starting pose (PnP's).
        pts_2d: (m, 2) keypoints, px; pts_3d: (m, 3) their model points, mm.
        K: (3, 3) intrinsics, px.
        points: (n, 3) model points for the silhouette's extent, mm (the convex hull's vertices).
        bbox_xywh: the detection's box (x, y, w, h), px.
        image_size: (width, height), px.
        keypoint_px: noise of a keypoint, px.
        edge_px: noise of a box edge, px.

    Returns:
        (R (3, 3), t (3,) mm), or None when the box has fewer than three edges inside the
        image or the fit fails (non-finite, or behind the camera).
    """
    edges = box_edges(bbox_xywh)
    use = _inside(edges, image_size)
    t_box = _fit_translation(R, t, points, K, edges, use)
    if t_box is None:
        return None
    p2, p3 = np.asarray(pts_2d, np.float64), np.asarray(pts_3d, np.float64)

    def residuals(x: np.ndarray) -> np.ndarray:
        Rx = cv2.Rodrigues(x[:3])[0]
        uv = project(transform(Rx, x[3:], p3), K)
        uh = project(transform(Rx, x[3:], points), K)
        ext = np.array([uh[:, 0].min(), uh[:, 1].min(), uh[:, 0].max(), uh[:, 1].max()])
        return np.concatenate([((uv - p2) / keypoint_px).ravel(), ((ext - edges) / edge_px)[use]])

    x0 = np.concatenate([cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel(), t_box])
    x = least_squares(residuals, x0, method="lm").x
    R1, t1 = cv2.Rodrigues(x[:3])[0], x[3:]
    if not np.all(np.isfinite(x)) or np.any(transform(R1, t1, points)[:, 2] <= 0):
        return None
    return R1, t1
