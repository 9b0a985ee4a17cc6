"""Pose error functions, vectorized over poses where the math allows.

Conventions (BOP): R (3, 3) and t (3,) mm map model to camera coordinates; a batch of
B poses is R (B, 3, 3), t (B, 3); model points pts (n, 3) mm are the vertices of the
*eval* models (``models_eval``), as bop_toolkit uses them. K is the (3, 3) intrinsic
matrix, pixel coordinates in px. Definitions follow bop_toolkit ``pose_error.py``
(Hodan et al., ECCVW 2016 and ECCV 2018; BOP Challenge 2019):

- ADD: mean distance of corresponding model points (Hinterstoisser et al., ACCV 2012).
- ADD-S (bop_toolkit "adi"): mean distance from each GT-posed point to its nearest
  estimate-posed point.
- re: rotation error in degrees, acos((tr(R_e R_g^-1) - 1) / 2), clipped to [-1, 1];
  te: translation error ||t_e - t_g|| mm; proj: mean 2D distance of projected points px.
- MSSD: min over symmetry transforms S of max_p ||x_e(p) - x_g(S p)|| (mm). Exact
  shortcut: the max of the convex function p -> ||A p + b|| over a point set is
  attained at a vertex of its convex hull, so only hull vertices are visited (same
  value to the last bit up to float summation order). bop_toolkit's shortcut: MSSD is
  infinite when the two model centres are at least one diameter apart.
- MSPD: min over S of max_p ||pi(x_e(p)) - pi(x_g(S p))|| px (all points: projection
  is not affine, so no hull shortcut).
- VSD: visible surface discrepancy with bop_toolkit's pixel conventions (distance
  images from depth with integer pixel coordinates u - cx, visibility in "bop19"
  mode where a pixel with no test depth counts as visible, float32 visibility test,
  float64 distances), "step" (BOP19) or "tlinear" (Hodan et al. 2016) cost, and the
  shortcut of bop_toolkit: VSD is 1 for every tau when the projections of the two
  bounding spheres do not overlap (``sphere_projections_overlap``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.spatial import ConvexHull, cKDTree

# --- small geometry helpers ---------------------------------------------------------------


def transform(R: np.ndarray, t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply rigid pose(s) to points.

    Args:
        R: (..., 3, 3) rotation(s).
        t: (..., 3) translation(s), mm.
        pts: (n, 3) points, mm.

    Returns:
        (..., n, 3) ``R p + t`` for every point p, mm.
    """
    return pts @ np.swapaxes(np.asarray(R), -1, -2) + np.asarray(t)[..., None, :]


def project(pts_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project camera-frame points to pixels (bop_toolkit's project_pts: K p divided by z).

    Args:
        pts_cam: (..., n, 3) camera-frame points, mm.
        K: (3, 3) intrinsic matrix.

    Returns:
        (..., n, 2) pixel coordinates (u, v), px.
    """
    p = pts_cam @ np.asarray(K).T
    return p[..., :2] / p[..., 2:3]


def hull_points(pts: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull of a point set.

    Args:
        pts: (n, 3) points.

    Returns:
        (k, 3) the hull vertices in their original order, or all of ``pts`` when the hull
        is degenerate (flat or tiny point sets).
    """
    try:
        return pts[np.sort(ConvexHull(pts).vertices)]
    except Exception:  # flat or tiny point sets
        return pts


# --- errors of one or many poses -------------------------------------------------------------


def add(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """ADD: mean distance of corresponding model points.

    Args:
        R_e, t_e: estimated pose, (3, 3) and (3,) mm, or a batch (B, 3, 3) and (B, 3).
        R_g, t_g: GT pose, same shapes (batches broadcast against each other).
        pts: (n, 3) model points, mm.

    Returns:
        () or (B,) ADD in mm.
    """
    return np.linalg.norm(transform(R_e, t_e, pts) - transform(R_g, t_g, pts), axis=-1).mean(-1)


def adds(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """ADD-S: mean nearest-neighbour distance from GT-posed to estimate-posed points.

    Args:
        R_e, t_e: estimated pose, (3, 3) and (3,) mm, or a batch (B, 3, 3) and (B, 3).
        R_g, t_g: GT pose, same shapes (a batch of 1 is repeated against the other).
        pts: (n, 3) model points, mm.

    Returns:
        () when both poses are single, else (B,) ADD-S in mm.
    """
    single = np.ndim(R_e) == 2 and np.ndim(R_g) == 2
    pe = transform(np.asarray(R_e, float).reshape(-1, 3, 3), np.asarray(t_e, float).reshape(-1, 3), pts)
    pg = transform(np.asarray(R_g, float).reshape(-1, 3, 3), np.asarray(t_g, float).reshape(-1, 3), pts)
    B = max(len(pe), len(pg))
    out = np.array([cKDTree(pe[b % len(pe)]).query(pg[b % len(pg)], k=1)[0].mean() for b in range(B)])
    return out[0] if single else out


def add_or_adds(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray,
                symmetric: bool) -> np.ndarray:
    """ADD(-S): ADD-S for objects flagged symmetric, ADD otherwise.

    Args:
        R_e, t_e, R_g, t_g, pts: as for :func:`add`.
        symmetric: whether the object is symmetric.

    Returns:
        () or (B,) the error in mm.
    """
    return adds(R_e, t_e, R_g, t_g, pts) if symmetric else add(R_e, t_e, R_g, t_g, pts)


def rotation_error(R_e: np.ndarray, R_g: np.ndarray) -> np.ndarray:
    """Rotation error: the angle of R_e R_g^-1, acos((tr - 1) / 2) with the cosine clipped.

    Args:
        R_e: (..., 3, 3) estimated rotation(s).
        R_g: (..., 3, 3) GT rotation(s).

    Returns:
        (...) angles in degrees, in [0, 180].
    """
    cos = 0.5 * (np.trace(np.asarray(R_e) @ np.linalg.inv(R_g), axis1=-2, axis2=-1) - 1.0)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def translation_error(t_e: np.ndarray, t_g: np.ndarray) -> np.ndarray:
    """Translation error ||t_e - t_g||.

    Args:
        t_e: (..., 3) estimated translation(s), mm.
        t_g: (..., 3) GT translation(s), mm.

    Returns:
        (...) distances in mm.
    """
    return np.linalg.norm(np.asarray(t_e) - np.asarray(t_g), axis=-1)


def projection_error(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray,
                     pts: np.ndarray) -> np.ndarray:
    """Mean 2D distance of projected model points (bop_toolkit "proj").

    Args:
        R_e, t_e, R_g, t_g: poses as for :func:`add`.
        K: (3, 3) intrinsic matrix.
        pts: (n, 3) model points, mm.

    Returns:
        () or (B,) mean distance in px.
    """
    return np.linalg.norm(project(transform(R_e, t_e, pts), K) - project(transform(R_g, t_g, pts), K),
                          axis=-1).mean(-1)


def _sym_gt(R_g: np.ndarray, t_g: np.ndarray, sym_R: np.ndarray, sym_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GT poses composed with each symmetry: R_g S_R (S, 3, 3), R_g S_t + t_g (S, 3)."""
    return R_g @ sym_R, sym_t @ R_g.T + t_g


def mssd(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray,
         sym_R: np.ndarray, sym_t: np.ndarray, diameter: float | None = None, convex_hull: bool = True) -> float:
    """MSSD of one estimate against one GT pose.

    One compiled pass per symmetry with bop_toolkit's arithmetic (``pose_error.mssd``:
    both posed points, then the norm of their difference; a symmetry stops once it
    cannot win).

    Args:
        R_e, t_e: estimated pose, (3, 3) and (3,) mm.
        R_g, t_g: GT pose, (3, 3) and (3,) mm.
        pts: (n, 3) model points, mm; may already be hull vertices (then pass
            ``convex_hull=False`` to skip recomputing the hull).
        sym_R: (S, 3, 3) symmetry rotations (identity included), e.g. from
            :func:`evaluation.geometry.symmetry.symmetry_transforms`.
        sym_t: (S, 3) symmetry translations, mm.
        diameter: object diameter, mm; when given, the error is inf once
            ||t_e - t_g|| >= diameter (bop_toolkit's shortcut).
        convex_hull: visit only the hull vertices of ``pts`` (same value).

    Returns:
        MSSD in mm (inf by the diameter shortcut).
    """
    if diameter is not None and np.linalg.norm(np.asarray(t_e) - np.asarray(t_g)) >= diameter:
        return math.inf
    p = hull_points(pts) if convex_hull else pts
    Rs, ts = _sym_gt(np.asarray(R_g, np.float64), np.asarray(t_g, np.float64), sym_R, sym_t)
    return float(_mssd_kernel(np.ascontiguousarray(p, np.float64), np.ascontiguousarray(R_e, np.float64),
                              np.asarray(t_e, np.float64).reshape(3), np.ascontiguousarray(Rs),
                              np.ascontiguousarray(ts)))


@njit(cache=True, nogil=True)
def _mssd_kernel(pts, R_e, t_e, Rs, ts):  # pragma: no cover - compiled
    n = pts.shape[0]
    xe = np.empty((n, 3))
    for i in range(n):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        for r in range(3):
            xe[i, r] = R_e[r, 0] * x + R_e[r, 1] * y + R_e[r, 2] * z + t_e[r]
    best = np.inf
    for s in range(Rs.shape[0]):
        R, t = Rs[s], ts[s]
        worst = 0.0
        for i in range(n):
            x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
            dx = xe[i, 0] - (R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0])
            dy = xe[i, 1] - (R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1])
            dz = xe[i, 2] - (R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2])
            d = dx * dx + dy * dy + dz * dz
            if d > worst:
                worst = d
                if worst >= best:
                    break  # this symmetry cannot beat the best one
        best = min(best, worst)
    return np.sqrt(best)


def mspd(R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray, pts: np.ndarray,
         sym_R: np.ndarray, sym_t: np.ndarray) -> float:
    """MSPD of one estimate against one GT pose (all model points).

    bop_toolkit's arithmetic (``misc.project_pts``): P = K [R | t], then (P [p; 1]) divided
    by its third row, for the estimate and for each symmetric GT pose; one fused compiled
    pass per symmetry, which stops once the symmetry cannot win.

    Args:
        R_e, t_e: estimated pose, (3, 3) and (3,) mm.
        R_g, t_g: GT pose, (3, 3) and (3,) mm.
        K: (3, 3) intrinsic matrix.
        pts: (n, 3) model points, mm.
        sym_R: (S, 3, 3) symmetry rotations (identity included).
        sym_t: (S, 3) symmetry translations, mm.

    Returns:
        MSPD in px.
    """
    K = np.asarray(K, np.float64)
    Rs, ts = _sym_gt(np.asarray(R_g, np.float64), np.asarray(t_g, np.float64), sym_R, sym_t)
    P_e = K @ np.hstack([np.asarray(R_e, np.float64), np.asarray(t_e, np.float64).reshape(3, 1)])
    P_s = K[None] @ np.concatenate([Rs, ts[:, :, None]], axis=2)  # (S, 3, 4)
    return float(_mspd_kernel(np.ascontiguousarray(pts, np.float64), np.ascontiguousarray(P_e),
                              np.ascontiguousarray(P_s)))


@njit(cache=True, nogil=True)
def _mspd_kernel(pts, P_e, P_s):  # pragma: no cover - compiled
    n = pts.shape[0]
    S = P_s.shape[0]
    ue = np.empty(n if S > 1 else 0)
    ve = np.empty(n if S > 1 else 0)
    best = np.inf
    for s in range(S):
        P = P_s[s]
        worst = 0.0
        for i in range(n):
            x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
            if s == 0:
                w = P_e[2, 0] * x + P_e[2, 1] * y + P_e[2, 2] * z + P_e[2, 3]
                u0 = (P_e[0, 0] * x + P_e[0, 1] * y + P_e[0, 2] * z + P_e[0, 3]) / w
                v0 = (P_e[1, 0] * x + P_e[1, 1] * y + P_e[1, 2] * z + P_e[1, 3]) / w
                if S > 1:
                    ue[i] = u0
                    ve[i] = v0
            else:
                u0 = ue[i]
                v0 = ve[i]
            w = P[2, 0] * x + P[2, 1] * y + P[2, 2] * z + P[2, 3]
            du = u0 - (P[0, 0] * x + P[0, 1] * y + P[0, 2] * z + P[0, 3]) / w
            dv = v0 - (P[1, 0] * x + P[1, 1] * y + P[1, 2] * z + P[1, 3]) / w
            d = du * du + dv * dv
            if d > worst:
                worst = d
                if worst >= best:
                    break  # this symmetry cannot beat the best one (never in the first pass: best is inf)
        best = min(best, worst)
    return np.sqrt(best)


# --- VSD ------------------------------------------------------------------------------------


def sphere_projections_overlap(radius: float, t1: np.ndarray, t2: np.ndarray) -> bool:
    """bop_toolkit's ``overlapping_sphere_projections``: whether two sphere projections overlap.

    Approximated as bop_toolkit does: the distance of the normalized centre projections
    is below radius (1/z1 + 1/z2).

    Args:
        radius: sphere radius, mm.
        t1, t2: (3,) sphere centres in the camera frame, mm.

    Returns:
        Whether they overlap (False when a centre has z = 0).
    """
    if t1[2] == 0 or t2[2] == 0:
        return False
    d = np.linalg.norm(t1[:2] / t1[2] - t2[:2] / t2[2])
    return bool(d < radius * (1.0 / t1[2] + 1.0 / t2[2]))


def depth_to_distance(depth: np.ndarray, K: np.ndarray, offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Distance from the camera centre of each pixel of a depth image.

    Pixel (u, v) uses integer coordinates (u - cx) / fx as bop_toolkit does.

    Args:
        depth: (h, w) z-depth, mm (0 = missing); may be a crop of the full image.
        K: (3, 3) intrinsic matrix of the full image.
        offset: (x0, y0) px, the crop's top-left pixel in the full image.

    Returns:
        (h, w) float64 distances, mm (0 where depth is 0).
    """
    h, w = depth.shape
    xs = (np.arange(offset[0], offset[0] + w) - K[0, 2]) / np.float64(K[0, 0])
    ys = (np.arange(offset[1], offset[1] + h) - K[1, 2]) / np.float64(K[1, 1])
    return np.sqrt(np.multiply(xs[None, :], depth) ** 2 + np.multiply(ys[:, None], depth) ** 2
                   + depth.astype(np.float64) ** 2)


def vsd(depth_test: np.ndarray, depth_est: np.ndarray, depth_gt: np.ndarray, K: np.ndarray, delta: float,
        taus: np.ndarray, diameter: float | None = None, cost: str = "step",
        offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """VSD for each misalignment tolerance in ``taus``.

    All three depth images are crops of the same window of the image with top-left pixel
    ``offset`` (any window containing both renders gives the full-image result).

    Args:
        depth_test: (h, w) test depth, mm (0 = missing).
        depth_est: (h, w) rendered z-depth of the model in the estimated pose, mm
            (0 = no object).
        depth_gt: (h, w) rendered z-depth of the model in the GT pose, mm (0 = no object).
        K: (3, 3) intrinsic matrix of the full image.
        delta: visibility tolerance, mm.
        taus: (T,) misalignment tolerances: fractions of the diameter when ``diameter``
            is given (BOP19), else mm.
        diameter: object diameter, mm; when given, pixel distances are divided by it.
        cost: ``"step"`` (BOP19) or ``"tlinear"`` (Hodan et al. 2016).
        offset: (x0, y0) px, the window's top-left pixel.

    Returns:
        (T,) VSD in [0, 1] (all 1 when neither render is visible).

    Raises:
        ValueError: unknown ``cost``.
    """
    taus = np.atleast_1d(np.asarray(taus, dtype=np.float64))
    dist_test = depth_to_distance(depth_test, K, offset)
    dist_gt = depth_to_distance(depth_gt, K, offset)
    dist_est = depth_to_distance(depth_est, K, offset)
    t32 = dist_test.astype(np.float32)
    missing = dist_test == 0
    visib_gt = ((dist_gt.astype(np.float32) - t32 <= delta) | missing) & (dist_gt > 0)
    visib_est = ((dist_est.astype(np.float32) - t32 <= delta) | missing) & (dist_est > 0)
    visib_est |= visib_gt & (dist_est > 0)
    inter = visib_gt & visib_est
    union_count = int((visib_gt | visib_est).sum())
    if union_count == 0:
        return np.ones(len(taus))
    comp_count = union_count - int(inter.sum())
    dists = np.abs(dist_gt[inter] - dist_est[inter])
    if diameter is not None:
        dists = dists / diameter
    if cost == "step":
        costs = (dists[None, :] >= taus[:, None]).sum(1).astype(np.float64)
    elif cost == "tlinear":
        costs = np.minimum(dists[None, :] / taus[:, None], 1.0).sum(1)
    else:
        raise ValueError(f"unknown VSD cost {cost!r} (step or tlinear)")
    return (costs + comp_count) / float(union_count)


# --- curves of the paper's metrics ------------------------------------------------------------


def auc_adds(errors_mm: np.ndarray, max_error_m: float = 0.1) -> float:
    """YCB-Video AUC (PoseCNN's VOCap) of ADD or ADD-S errors.

    Errors are converted to metres, those above ``max_error_m`` become inf, and the area
    under the accuracy-threshold curve over [0, max_error_m] is normalized to [0, 1]. As
    in PoseCNN's YCB-Video toolbox (the source of published numbers), each interval
    (d_{k-1}, d_k] between sorted errors is credited with the accuracy k / n reached at
    its right end (slightly above the exact integral for small n).

    Args:
        errors_mm: (n,) errors of all targets, mm, inf for missing estimates.
        max_error_m: the curve's upper threshold, m.

    Returns:
        AUC in [0, 1] (0 for no targets or no finite error).
    """
    d = np.sort(np.asarray(errors_mm, dtype=np.float64) / 1000.0)
    n = len(d)
    if n == 0:
        return 0.0
    d[d > max_error_m] = np.inf
    acc = np.arange(1, n + 1) / n
    finite = np.isfinite(d)
    if not finite.any():
        return 0.0
    rec, prec = d[finite], acc[finite]
    mrec = np.concatenate([[0.0], rec, [max_error_m]])
    mpre = np.concatenate([[0.0], prec, [prec[-1]]])
    mpre = np.maximum.accumulate(mpre)
    i = np.nonzero(mrec[1:] != mrec[:-1])[0] + 1
    return float(np.sum((mrec[i] - mrec[i - 1]) * mpre[i]) / max_error_m)
