"""Automatic symmetry annotation of object models (BOP ``models_info.json`` form).

A symmetry is a rigid transform x -> R x + t (t in mm) that maps the model's surface onto
itself. :func:`find_symmetries` estimates the discrete symmetries and the continuous
rotation axes of a mesh:

1. Every symmetry fixes the area centroid c of the surface and commutes with its
   second-moment (inertia) tensor about c, so its rotation axis is a principal axis or
   lies in the eigenspace of a degenerate pair of principal moments. The moments give
   the candidate rotations about c: all distinct: the half-turns about the three
   principal axes; a (near-)degenerate pair with unique axis a: first a continuous
   symmetry about a is tested, then rotations about a on a 7.5 degree grid (n-fold axes)
   and half-turns about axes perpendicular to a on a 7.5 degree grid (dihedral flips);
   all three (near-)equal (cube-, tetrahedron-, sphere-like): the 24 rotations of the
   cube, the 60 of the icosahedron and random rotations, in the principal frame.
2. Each candidate is refined to its nearest local optimum by point-to-plane ICP of the
   surface onto itself, rotating about c (batched, trimmed correspondences; fixing c
   keeps ICP from sliding onto a partial self-match of a scan); optima at the identity,
   duplicates and those far from a symmetry on a dense surface sample are dropped.
3. A transform is accepted when its residual is within the tolerance. The residual is the
   exact point-to-mesh distance (mm) of the model's vertices and of surface samples moved
   by the transform (:class:`MeshDistance`, numba). CAD models: max. distance <=
   ``tol_mm``. Scans (``scan_tol`` set): the ``scan_quantile`` (90 %) of the distances
   <= max(``tol_mm``, ``scan_tol`` x diameter); the max. is still reported.
4. A continuous axis is accepted when rotations by four unrelated angles
   (``CONTINUOUS_TEST_ANGLES``) about it all pass. Candidate axes: the unique axis of a
   degenerate pair and the axis of any accepted rotation of order 0 or > ``max_order``.
5. The accepted rotations are closed into a group (products are verified too). A
   transform within 2e-3 of a signed permutation matrix becomes it; otherwise angles
   within 0.5 degree of 2 pi k / n and axes within ~0.1 degree of a coordinate axis are
   snapped, the axis through c; the snapped transform is kept when its residual is not
   worse (CAD models get exact values).

The result follows BOP's convention (``evaluation.geometry.symmetry``): without a
continuous symmetry, ``symmetries_discrete`` lists every non-identity element of the
group (a D_n model: n - 1 rotations and n half-turns); with one, BOP combines each
discrete transform with every continuous rotation, so ``symmetries_discrete`` holds one
half-turn perpendicular to the axis when the model has one (a cylinder), else nothing (a
cone). A continuous axis is reported with the point of the axis nearest to the model
origin as ``offset`` (mm).

Limits: a sphere-like model (continuous about several axes) is reported with each axis
found, which BOP's discretization cannot combine into all rotations; reflections are not
symmetries in BOP's sense and are not searched.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from numba import njit
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from evaluation.bop.atomic import write_json
from evaluation.bop.models import (
    ContinuousSymmetry,
    ModelInfo,
    compute_model_info,
    diameter,
    info_to_json,
    load_model,
    model_path,
    read_models_info,
)
from evaluation.bop.validate import FormatError, load_json

from .geometry.transforms import axis_angle_to_matrix, make_T

#: Tolerance of CAD models (mm): max. surface distance of an accepted transform.
TOL_MM = 0.5
#: Relative tolerance of scans (fraction of the diameter) on the SCAN_QUANTILE residual,
#: the default of ``evaluate symmetries --scan``.
SCAN_TOL = 0.025
#: Quantile of the surface distances compared with the tolerance of scans.
SCAN_QUANTILE = 0.9
#: Relative gap of two principal moments (to the largest) below which they count as equal
#: (twice this for scans).
DEGENERATE_GAP = 0.05
#: Angles (rad) tested about a candidate continuous axis: none near 2 pi k / n for small n.
CONTINUOUS_TEST_ANGLES = (0.37, 1.9, 3.3, 5.55)
#: Largest rotation order recognized (angles 2 pi k / n); see ``DiscreteSymmetry.order``.
MAX_ORDER = 72


@dataclass(frozen=True)
class DiscreteSymmetry:
    """One accepted discrete symmetry.

    Attributes:
        T: (4, 4) rigid transform x -> R x + t, t in mm.
        axis: (3,) unit rotation axis, its largest component positive.
        angle: rotation angle about ``axis`` in rad, in (0, 2 pi).
        order: n when the angle is 2 pi k / n with gcd(k, n) = 1 and n <= MAX_ORDER, else 0.
        residual_max: max. distance (mm) of the moved vertices and surface samples to the
            surface.
        residual_q: the result's ``quantile`` of the same distances (mm).
        residual_median: their median (mm).
    """

    T: np.ndarray
    axis: np.ndarray
    angle: float
    order: int
    residual_max: float
    residual_q: float
    residual_median: float


@dataclass(frozen=True)
class ContinuousAxis:
    """One accepted continuous rotational symmetry.

    Attributes:
        axis: (3,) unit axis direction, its largest component positive.
        offset: (3,) point of the axis nearest to the model origin (mm).
        residual_max: max. over the test angles of the max. surface distance (mm).
        residual_q: max. over the test angles of the distance quantile (mm).
        residual_median: max. over the test angles of the median distance (mm).
    """

    axis: np.ndarray
    offset: np.ndarray
    residual_max: float
    residual_q: float
    residual_median: float


@dataclass(frozen=True)
class SymmetryResult:
    """What :func:`find_symmetries` found.

    Attributes:
        discrete: the BOP ``symmetries_discrete`` (see the module doc) with residuals.
        continuous: the BOP ``symmetries_continuous`` with residuals.
        group_order: number of discrete poses including the identity (without a continuous
            symmetry ``len(discrete) + 1``; with one, the number of its cosets: 1 or 2).
        centre: (3,) area centroid of the surface (mm), fixed by every symmetry.
        diameter: max. distance between two vertices (mm).
        tolerance_mm: tolerance applied to the residual quantile (mm).
        quantile: the residual quantile compared with the tolerance (1.0: the max.).
        inertia_case: ``distinct``, ``pair`` or ``triple`` (equal principal moments).
        notes: remarks, e.g. a product of accepted transforms that fails the tolerance.
    """

    discrete: list[DiscreteSymmetry]
    continuous: list[ContinuousAxis]
    group_order: int
    centre: np.ndarray
    diameter: float
    tolerance_mm: float
    quantile: float
    inertia_case: str
    notes: list[str] = field(default_factory=list)

    @property
    def transforms(self) -> np.ndarray:
        """(n, 4, 4) the discrete symmetries (t in mm), as ``symmetries_discrete``."""
        return np.array([_clean(d.T) for d in self.discrete]).reshape(-1, 4, 4)

    def continuous_symmetries(self) -> tuple[ContinuousSymmetry, ...]:
        """The continuous axes as ``evaluation.bop.ContinuousSymmetry``."""
        return tuple(ContinuousSymmetry(axis=_clean(c.axis), offset=_clean(c.offset)) for c in self.continuous)

    def models_info_fields(self) -> dict:
        """``symmetries_discrete`` (row-major 4x4 lists, mm) and ``symmetries_continuous``
        (``{axis, offset}``) as in ``models_info.json``; a key is absent when empty."""
        out: dict = {}
        if self.discrete:
            out["symmetries_discrete"] = [T.reshape(16).tolist() for T in self.transforms]
        if self.continuous:
            out["symmetries_continuous"] = [{"axis": s.axis.tolist(), "offset": s.offset.tolist()}
                                            for s in self.continuous_symmetries()]
        return out

    def apply_to(self, info: ModelInfo) -> ModelInfo:
        """``info`` with its symmetries replaced by these."""
        return ModelInfo(diameter=info.diameter, min=info.min, size=info.size,
                         symmetries_discrete=self.transforms, symmetries_continuous=self.continuous_symmetries())

    def to_json(self) -> dict:
        """A JSON-able report: the models_info fields, then residuals (mm) and angles (deg)."""
        return {
            **self.models_info_fields(),
            "residuals_discrete": [
                {"angle_deg": math.degrees(d.angle), "axis": _clean(d.axis).tolist(), "order": d.order,
                 **_residual_json(d)} for d in self.discrete],
            "residuals_continuous": [_residual_json(c) for c in self.continuous],
            "group_order": self.group_order,
            "centre": self.centre.tolist(),
            "diameter": self.diameter,
            "tolerance_mm": self.tolerance_mm,
            "quantile": self.quantile,
            "inertia_case": self.inertia_case,
            "notes": list(self.notes),
        }


def _residual_json(s: DiscreteSymmetry | ContinuousAxis) -> dict:
    return {"residual_max_mm": s.residual_max, "residual_q_mm": s.residual_q,
            "residual_median_mm": s.residual_median}


def _clean(a: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """A copy with values within eps of an integer set to it (exact 0, +-1 in the output)."""
    a = np.array(a, dtype=np.float64)
    r = np.round(a)
    near = np.abs(a - r) < eps
    a[near] = r[near]
    return a + 0.0  # no -0.0


# --- surface geometry -------------------------------------------------------------------------

def surface_moments(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Exact area-weighted centroid and second-moment tensor of a triangle surface.

    Args:
        vertices: (n, 3) mm.
        faces: (m, 3) vertex indices.

    Returns:
        centroid (3,) mm, second moments (3, 3) mm^2 about it per unit area, area (mm^2).

    Raises:
        ValueError: the surface has zero area.
    """
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if not total > 0:
        raise ValueError("the surface has zero area")
    c = (area[:, None] * tri.mean(axis=1)).sum(0) / total
    x = tri - c
    s = x.sum(axis=1)
    # the integral of x x^T over a triangle is A / 12 (sum_i v_i v_i^T + s s^T), s = sum_i v_i
    second = np.einsum("f,fvi,fvj->ij", area, x, x) + np.einsum("f,fi,fj->ij", area, s, s)
    return c, second / (12.0 * total), total


def principal_axes(moments: np.ndarray, gap: float = DEGENERATE_GAP) -> tuple[np.ndarray, np.ndarray, str, int]:
    """Principal axes of a second-moment tensor and which moments are equal.

    Args:
        moments: (3, 3) symmetric tensor.
        gap: relative difference (to the largest eigenvalue) below which two are equal.

    Returns:
        eigenvalues (3,) ascending; axes (3, 3) as columns, right-handed; the case
        ``distinct``, ``pair`` or ``triple``; for ``pair`` the column of the unique axis
        (the eigenvalue not in the pair), else -1.
    """
    w, V = np.linalg.eigh(moments)
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    scale = max(float(w[-1]), 1e-300)
    d01, d12 = (w[1] - w[0]) / scale, (w[2] - w[1]) / scale
    if d01 < gap and d12 < gap:
        return w, V, "triple", -1
    if d01 < gap or d12 < gap:
        return w, V, "pair", 2 if d01 <= d12 else 0
    return w, V, "distinct", -1


# --- exact point-to-mesh distance (numba) -------------------------------------------------------

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(inline="always", **_JIT)
def _tri_d2(px, py, pz, T, j):
    """Squared distance of point p to triangle T[j] (Ericson, Real-Time Collision
    Detection, 5.1.5: the closest point by Voronoi regions)."""
    ax, ay, az = T[j, 0, 0], T[j, 0, 1], T[j, 0, 2]
    abx, aby, abz = T[j, 1, 0] - ax, T[j, 1, 1] - ay, T[j, 1, 2] - az
    acx, acy, acz = T[j, 2, 0] - ax, T[j, 2, 1] - ay, T[j, 2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return apx * apx + apy * apy + apz * apz
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bpx * bpx + bpy * bpy + bpz * bpz
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cpx * cpx + cpy * cpy + cpz * cpz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        x, y, z = apx - v * abx, apy - v * aby, apz - v * abz
        return x * x + y * y + z * z
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        x, y, z = apx - w * acx, apy - w * acy, apz - w * acz
        return x * x + y * y + z * z
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        x = bpx - w * (acx - abx)
        y = bpy - w * (acy - aby)
        z = bpz - w * (acz - abz)
        return x * x + y * y + z * z
    den = 1.0 / (va + vb + vc)
    v, w = vb * den, vc * den
    x = apx - abx * v - acx * w
    y = apy - aby * v - acy * w
    z = apz - abz * v - acz * w
    return x * x + y * y + z * z


@njit(**_JIT)
def _knn_distances(P, T, cen, rad, knn, dk, big, r_small, out, more):
    """Exact distance of each point P[i] to its knn nearest small triangles (by centroid)
    and to every big one (skipping those whose bounding sphere (cen, rad) is farther than
    the best so far); more[i] is set when a small triangle beyond the knn could be nearer
    (the distance exceeds dk[i], the farthest knn centroid, minus r_small)."""
    for i in range(P.shape[0]):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        best = np.inf
        for k in range(knn.shape[1]):
            j = knn[i, k]
            if j >= 0:
                best = min(best, _tri_d2(px, py, pz, T, j))
        for k in range(big.shape[0]):
            j = big[k]
            dx, dy, dz = px - cen[j, 0], py - cen[j, 1], pz - cen[j, 2]
            lb = np.sqrt(dx * dx + dy * dy + dz * dz) - rad[j]
            if lb > 0.0 and lb * lb >= best:
                continue
            best = min(best, _tri_d2(px, py, pz, T, j))
        out[i] = np.sqrt(best)
        more[i] = out[i] > dk[i] - r_small


@njit(**_JIT)
def _list_distances(P, T, cen, rad, indptr, indices, out):
    """out[i] = min(out[i], distance of P[i] to the triangles indices[indptr[i]:indptr[i + 1]])."""
    for i in range(P.shape[0]):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        best = out[i] * out[i]
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            dx, dy, dz = px - cen[j, 0], py - cen[j, 1], pz - cen[j, 2]
            lb = np.sqrt(dx * dx + dy * dy + dz * dz) - rad[j]
            if lb > 0.0 and lb * lb >= best:
                continue
            best = min(best, _tri_d2(px, py, pz, T, j))
        out[i] = np.sqrt(best)


class MeshDistance:
    """Exact point-to-surface distances of a triangle mesh (mm): what
    ``trimesh.proximity.closest_point`` gives (to ~1e-9 mm), tens of times faster.

    Each point is tested against its ``knn`` nearest triangles by centroid and the few
    large ones first; only when a farther triangle could still be nearer, against all
    triangles within reach (a ball query), with bounding-sphere pruning throughout.

    Args:
        vertices: (n, 3) mm.
        faces: (m, 3) vertex indices (zero-area faces are ignored).
        knn: nearest triangles tried first per point.
        brute_force: meshes with at most this many faces test every face for every point
            (faster than the search on CAD meshes of few, long triangles).

    Raises:
        ValueError: no face of non-zero area.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, knn: int = 48, brute_force: int = 4000) -> None:
        T = np.asarray(vertices, np.float64)[np.asarray(faces)]
        T = T[np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1) > 0]
        if not len(T):
            raise ValueError("the mesh has no face of non-zero area")
        self.T = np.ascontiguousarray(T)
        self.cen = self.T.mean(axis=1)
        self.rad = np.linalg.norm(self.T - self.cen[:, None], axis=2).max(axis=1)
        small = self.rad <= 2.0 * np.quantile(self.rad, 0.98)
        if len(T) <= brute_force:
            small[:] = False  # few triangles: all are tested every time (with pruning)
        self.big = np.nonzero(~small)[0].astype(np.int64)
        self.small = np.nonzero(small)[0].astype(np.int64)
        self.r_small = float(self.rad[self.small].max()) if len(self.small) else 0.0
        self.tree = cKDTree(self.cen[self.small]) if len(self.small) else None
        self.knn = min(knn, len(self.small))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Distances (n,) mm of (n, 3) points (mm) to the surface."""
        P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if self.tree is not None:
            dk, idx = self.tree.query(P, k=self.knn, workers=1)
            idx = self.small[np.asarray(idx).reshape(len(P), -1)]
            dk = np.asarray(dk, np.float64).reshape(len(P), -1)[:, -1]
        else:
            idx = np.full((len(P), 1), -1, np.int64)
            dk = np.full(len(P), np.inf)
        out = np.empty(len(P))
        more = np.zeros(len(P), np.bool_)
        _knn_distances(P, self.T, self.cen, self.rad, idx, dk, self.big, self.r_small, out, more)
        if more.any():
            sub = np.nonzero(more)[0]
            lists = self.tree.query_ball_point(P[sub], out[sub] + self.r_small, return_sorted=False)
            lens = np.fromiter((len(x) for x in lists), np.int64, len(lists))
            indptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
            flat = np.concatenate([np.asarray(x, np.int64) for x in lists]) if indptr[-1] else np.zeros(0, np.int64)
            o = out[sub].copy()
            _list_distances(np.ascontiguousarray(P[sub]), self.T, self.cen, self.rad, indptr, self.small[flat], o)
            out[sub] = o
        return out


def surface_distances(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Exact distances of points to the surface of a mesh.

    Args:
        mesh: the mesh, mm.
        points: (n, 3) points, mm.

    Returns:
        (n,) distances, mm.
    """
    return MeshDistance(mesh.vertices, mesh.faces)(points)


# --- samples of the surface -------------------------------------------------------------------

@dataclass
class _Surface:
    centre: np.ndarray  # (3,) area centroid
    moments: np.ndarray  # (3, 3)
    diameter: float
    dense: np.ndarray  # (N, 3) surface samples: the ICP target
    normals: np.ndarray  # (N, 3) their face normals
    tree: cKDTree
    src: np.ndarray  # (S, 3) surface samples moved by ICP
    probe: np.ndarray  # (P, 3) vertices (a fixed subset of large meshes) + surface samples
    screen: np.ndarray  # (Q, 3) a subset of probe for the fast checks
    spacing: float  # typical distance between dense samples (mm)
    exact: MeshDistance


def _prepare(mesh: trimesh.Trimesh, n_dense: int, n_src: int, n_probe_vertices: int, n_probe_samples: int,
             seed: int) -> _Surface:
    V = np.asarray(mesh.vertices, np.float64)
    F = np.asarray(mesh.faces, np.int64)
    tri = V[F]
    keep = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) > 0
    if not keep.any():
        raise ValueError("the mesh has no face of non-zero area")
    m = trimesh.Trimesh(V, F[keep], process=False)
    c, mom, area = surface_moments(V, F[keep])
    dense, fi = trimesh.sample.sample_surface(m, n_dense, seed=seed)
    src, _ = trimesh.sample.sample_surface(m, n_src, seed=seed + 1)
    used = np.unique(F[keep])
    rng = np.random.default_rng(seed + 2)
    verts = V[used] if len(used) <= n_probe_vertices else V[np.sort(rng.choice(used, n_probe_vertices, False))]
    samples, _ = trimesh.sample.sample_surface(m, n_probe_samples, seed=seed + 3)
    probe = np.concatenate([verts, samples])
    screen = probe[np.unique(np.linspace(0, len(probe) - 1, 1200).astype(int))]
    return _Surface(centre=c, moments=mom, diameter=diameter(V[used]),
                    dense=np.asarray(dense), normals=np.asarray(m.face_normals[fi]), tree=cKDTree(dense),
                    src=np.asarray(src), probe=probe, screen=screen, spacing=math.sqrt(area / n_dense),
                    exact=MeshDistance(V, F[keep]))


def _approx_distances(surf: _Surface, pts: np.ndarray, bound: float = np.inf) -> np.ndarray:
    """Fast distances (mm) of pts (..., 3) to the surface: to the tangent plane of the
    nearest dense sample, within [d - spacing, d] for the distance d to that sample; 1e30
    where d > bound."""
    shp = pts.shape[:-1]
    flat = pts.reshape(-1, 3)
    d, idx = surf.tree.query(flat, workers=1, distance_upper_bound=bound)
    ok = idx < len(surf.dense)
    out = np.full(len(flat), 1e30)  # finite: quantiles stay well defined
    plane = np.abs(np.einsum("ni,ni->n", flat[ok] - surf.dense[idx[ok]], surf.normals[idx[ok]]))
    out[ok] = np.minimum(np.maximum(plane, d[ok] - surf.spacing), d[ok])
    return out.reshape(shp)


# --- ICP ----------------------------------------------------------------------------------------

def _icp(surf: _Surface, R: np.ndarray, t: np.ndarray, src: np.ndarray, iters: int,
         about_centroid: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Point-to-plane ICP of src (S, 3) onto the surface from B starts R (B, 3, 3), t (B, 3).

    Gauss-Newton on the point-to-plane distances linearized about the centroid c, with
    correspondences beyond 3 x their median distance (at least 2 sample spacings) dropped;
    a start stops once its update moves no point by more than 1e-8 mm. about_centroid:
    rotations about c only (t = c - R c; every symmetry fixes c, and this keeps ICP from
    sliding onto a partial self-match of a scan), else a free rigid transform.
    Returns refined R (B, 3, 3), t (B, 3) mm.
    """
    R, t = np.array(R, np.float64), np.array(t, np.float64)
    c = surf.centre
    if about_centroid:
        t = c[None] - np.einsum("bij,j->bi", R, c)
    dof = 3 if about_centroid else 6
    floor = 2.0 * surf.spacing
    bound = max(0.15 * surf.diameter, 10.0 * surf.spacing)  # farther correspondences are noise
    active = np.arange(len(R))
    for _ in range(iters):
        if not len(active):
            break
        Ra, ta = R[active], t[active]
        q = np.einsum("bij,nj->bni", Ra, src) + ta[:, None]
        dist, idx = surf.tree.query(q.reshape(-1, 3), workers=1, distance_upper_bound=bound)
        dist, idx = dist.reshape(q.shape[:2]), np.minimum(idx, len(surf.dense) - 1)
        s, n = surf.dense[idx].reshape(q.shape), surf.normals[idx].reshape(q.shape)
        r = np.einsum("bni,bni->bn", q - s, n)
        w = (dist <= np.maximum(3.0 * np.median(dist, axis=1, keepdims=True), floor)).astype(np.float64)
        A = np.concatenate([np.cross(q - c, n), n], axis=2)[..., :dof]  # d r / d (omega, delta)
        H = np.einsum("bn,bni,bnj->bij", w, A, A)
        g = -np.einsum("bn,bni,bn->bi", w, A, r)
        H += (1e-6 * np.trace(H, axis1=1, axis2=2) + 1e-12)[:, None, None] * np.eye(dof)
        x = np.linalg.solve(H, g[..., None])[..., 0]
        Rw = Rotation.from_rotvec(x[:, :3]).as_matrix().reshape(-1, 3, 3)
        R[active] = np.einsum("bij,bjk->bik", Rw, Ra)
        t[active] = np.einsum("bij,bj->bi", Rw, ta - c) + c + (x[:, 3:] if dof == 6 else 0.0)
        step = np.abs(x[:, :3]).max(axis=1) * surf.diameter + (np.abs(x[:, 3:]).max(axis=1) if dof == 6 else 0.0)
        active = active[step > 1e-8]
    U, _, Vt = np.linalg.svd(R)  # orthonormal again
    R = np.einsum("bij,bjk->bik", U, Vt)
    if about_centroid:
        t = c[None] - np.einsum("bij,j->bi", R, c)
    return R, t


def icp_refine(mesh: trimesh.Trimesh, R: np.ndarray, t: np.ndarray, iters: int = 30, about_centroid: bool = True,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Refine transforms of a mesh onto itself by point-to-plane ICP (batched).

    Args:
        mesh: the model (mm).
        R: (B, 3, 3) start rotations.
        t: (B, 3) start translations (mm); ignored with ``about_centroid``.
        iters: max. Gauss-Newton iterations.
        about_centroid: refine rotations about the surface's area centroid only (what
            :func:`find_symmetries` does), else free rigid transforms.
        seed: seed of the surface samples.

    Returns:
        the nearest local optima: R (B, 3, 3) and t (B, 3) mm.
    """
    surf = _prepare(mesh, 20000, 300, 0, 0, seed)
    return _icp(surf, np.asarray(R).reshape(-1, 3, 3), np.asarray(t).reshape(-1, 3), surf.src, iters,
                about_centroid=about_centroid)


# --- rotations ------------------------------------------------------------------------------------

def _canonical_axis(a: np.ndarray) -> np.ndarray:
    """Unit vector, its largest component positive."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    return (a if a[int(np.argmax(np.abs(a)))] > 0 else -a) + 0.0


def _axis_angle(R: np.ndarray) -> tuple[np.ndarray, float]:
    """(canonical axis (3,), angle in [0, 2 pi)) of a rotation; axis z for the identity."""
    rv = Rotation.from_matrix(R).as_rotvec()
    ang = float(np.linalg.norm(rv))
    if ang < 1e-12:
        return np.array([0.0, 0.0, 1.0]), 0.0
    if ang > math.pi - 1e-6:  # a half-turn: the sign of the rotation vector is arbitrary
        M = R + R.T + 2.0 * np.eye(3)  # 4 a a^T
        axis = M[:, int(np.argmax(np.diag(M)))]
        return _canonical_axis(axis), math.pi
    axis = rv / ang
    canon = _canonical_axis(axis)
    return canon, ang if canon @ axis > 0 else 2.0 * math.pi - ang


def _order(angle: float, tol: float = 1e-4) -> int:
    """n when angle ~ 2 pi k / n (gcd(k, n) = 1, n <= MAX_ORDER, within tol rad), else 0."""
    for n in range(2, MAX_ORDER + 1):
        k = round(angle * n / (2.0 * math.pi))
        if 0 < k < n and math.gcd(k, n) == 1 and abs(angle - 2.0 * math.pi * k / n) < tol:
            return n
    return 0


def _fixed_point(R: np.ndarray, t: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The point of the rotation axis of x -> R x + t nearest to ``near``."""
    A = np.eye(3) - R
    p, *_ = np.linalg.lstsq(A, t - A @ near, rcond=1e-9)
    return near + p


def _ideal_axis(a: np.ndarray) -> np.ndarray:
    """A coordinate axis when a is within ~0.1 degree of one, else a (canonical)."""
    a = _canonical_axis(a)
    k = int(np.argmax(np.abs(a)))
    if a[k] > 1.0 - 1.5e-6:
        e = np.zeros(3)
        e[k] = 1.0
        return e
    return a


def _ideal_point(p: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The point of the line (p, axis) nearest to the origin, entries below 1e-6 mm zeroed."""
    q = p - (p @ axis) * axis
    q[np.abs(q) < 1e-6] = 0.0
    return q


def _rotation(axis: np.ndarray, angle: float, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t of the rotation by angle about the line through point along axis."""
    R = axis_angle_to_matrix(axis, np.array([angle]))[0]
    R[np.abs(R) < 1e-12] = 0.0
    t = point - R @ point
    t[np.abs(t) < 1e-9] = 0.0
    return R, t


def _snap(R: np.ndarray, t: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The idealized transform: a signed permutation matrix when within 2e-3 of one, else
    angle 2 pi k / n when within 0.5 degree and a coordinate axis when within ~0.1 degree;
    the axis through the centroid (every symmetry fixes it), offsets below 1e-6 mm zeroed."""
    Rr = np.round(R) + 0.0
    if np.abs(R - Rr).max() < 2e-3 and np.allclose(Rr @ Rr.T, np.eye(3)) and np.linalg.det(Rr) > 0:
        axis, _ = _axis_angle(Rr)
        p = _ideal_point(centre, axis)
        t2 = p - Rr @ p
        t2[np.abs(t2) < 1e-9] = 0.0
        return Rr, t2
    axis, ang = _axis_angle(R)
    n = _order(ang, tol=math.radians(0.5))
    if n:
        ang = 2.0 * math.pi * round(ang * n / (2.0 * math.pi)) / n
    axis = _ideal_axis(axis)
    return _rotation(axis, ang, _ideal_point(centre, axis))


# --- the search -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Criterion:
    tol: float  # mm, on the quantile
    quantile: float  # 1.0: the max.
    same: float  # mm: transforms closer than this (max. displacement) are the same


@dataclass(frozen=True)
class _Member:
    R: np.ndarray
    t: np.ndarray
    axis: np.ndarray
    angle: float
    order: int
    res: tuple[float, float, float]  # max, quantile, median (mm)

    def public(self) -> DiscreteSymmetry:
        return DiscreteSymmetry(T=make_T(self.R, self.t), axis=self.axis, angle=self.angle, order=self.order,
                                residual_max=self.res[0], residual_q=self.res[1], residual_median=self.res[2])


def _residual(surf: _Surface, R: np.ndarray, t: np.ndarray, crit: _Criterion,
              early: bool = True) -> tuple[float, float, float]:
    """(max, quantile, median) of the exact surface distances of the moved probe points (mm).

    early: first on the screening subset, returned when it clearly fails already (for CAD
    models exactly: its max. is a lower bound of the max.)."""
    if early:
        d = surf.exact(surf.screen @ R.T + t)
        q = float(np.quantile(d, crit.quantile))
        if q > (1.0 if crit.quantile >= 1.0 else 1.25) * crit.tol:
            return float(d.max()), q, float(np.median(d))
    d = surf.exact(surf.probe @ R.T + t)
    return float(d.max()), float(np.quantile(d, crit.quantile)), float(np.median(d))


def _screen_limit(surf: _Surface, crit: _Criterion, loose: float = 1.0) -> float:
    """Largest fast-distance quantile (mm) of a transform that may still pass."""
    return loose * (1.5 * crit.tol + 1.5 * surf.spacing)


def _screen_q(surf: _Surface, R: np.ndarray, t: np.ndarray, crit: _Criterion, loose: float = 1.0,
              step: int = 1) -> float:
    """The criterion's quantile of the fast distances of the moved screening points (every
    step-th) (mm); 1e30 when clearly beyond the limit."""
    pts = surf.screen[::step]
    d = _approx_distances(surf, pts @ R.T + t, bound=2.0 * _screen_limit(surf, crit, loose) + surf.spacing)
    return float(np.quantile(d, crit.quantile))


def _screen_ok(surf: _Surface, R: np.ndarray, t: np.ndarray, crit: _Criterion, loose: float = 1.0) -> bool:
    return _screen_q(surf, R, t, crit, loose) <= _screen_limit(surf, crit, loose)


def _displacement(surf: _Surface, R1: np.ndarray, t1: np.ndarray, R2: np.ndarray, t2: np.ndarray) -> float:
    """Max. distance (mm) between the screening points moved by two transforms."""
    return float(np.linalg.norm(surf.screen @ (R1 - R2).T + (t1 - t2), axis=1).max())


def _is_identity(surf: _Surface, R: np.ndarray, t: np.ndarray, crit: _Criterion) -> bool:
    return _displacement(surf, R, t, np.eye(3), np.zeros(3)) < crit.same


def _verify(surf: _Surface, R: np.ndarray, t: np.ndarray, crit: _Criterion) -> _Member | None:
    """The accepted member for R, t (snapped when that passes and is not worse), or None."""
    Rs, ts = _snap(R, t, surf.centre)
    res_s = _residual(surf, Rs, ts, crit)
    if res_s[1] <= crit.tol and crit.quantile >= 1.0:
        R, t, res = Rs, ts, res_s  # CAD: the ideal transform passes, take it
    else:
        res = _residual(surf, R, t, crit)
        if res_s[1] <= crit.tol and res_s[1] <= res[1] + 0.01 * crit.tol:
            R, t, res = Rs, ts, res_s
    if res[1] > crit.tol:
        return None
    axis, ang = _axis_angle(R)
    return _Member(R=R, t=t, axis=axis, angle=ang, order=_order(ang), res=res)


def _perp_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def _starts(V: np.ndarray, case: str, unique: int, step_deg: float, n_random: int, seed: int) -> np.ndarray:
    """Start rotations (K, 3, 3) about the centroid from the principal axes V (columns)."""
    out = [axis_angle_to_matrix(V[:, k], np.array([math.pi]))[0] for k in range(3)]
    if case == "pair":
        a = V[:, unique]
        u, v = _perp_basis(a)
        out += list(axis_angle_to_matrix(a, np.deg2rad(np.arange(step_deg, 360.0 - 1e-9, step_deg))))
        for phi in np.deg2rad(np.arange(0.0, 180.0 - 1e-9, step_deg)):
            out.append(axis_angle_to_matrix(math.cos(phi) * u + math.sin(phi) * v, np.array([math.pi]))[0])
    elif case == "triple":
        base = np.concatenate([Rotation.create_group("O").as_matrix(), Rotation.create_group("I").as_matrix(),
                               Rotation.random(n_random, random_state=seed).as_matrix()])
        out += list(np.einsum("ij,bjk,lk->bil", V, base, V))
    return np.array(out)


def _search(surf: _Surface, starts: np.ndarray, crit: _Criterion, max_order: int,
            continuous: list[ContinuousAxis]) -> list[_Member]:
    """ICP from every start about the centroid, then screening, deduplication, verification.

    An accepted rotation of order 0 or > max_order has its axis tested for a continuous
    symmetry (appended to ``continuous``); candidates about a continuous axis are skipped."""
    c = surf.centre
    t0 = c[None] - np.einsum("bij,j->bi", starts, c)
    R, t = _icp(surf, starts, t0, surf.src[:100], 8)  # coarse, all starts
    coarse = []
    for k in range(len(R)):
        if not _is_identity(surf, R[k], t[k], crit):
            q = _screen_q(surf, R[k], t[k], crit, loose=3.0, step=4)
            if q <= _screen_limit(surf, crit, loose=3.0):
                coarse.append((q, k))
    keep: list[int] = []
    for _, k in sorted(coarse):  # starts that met at one optimum: the best of them
        if not any(_displacement(surf, R[k], t[k], R[j], t[j]) < crit.same for j in keep):
            keep.append(k)
    if not keep:
        return []
    R, t = _icp(surf, R[keep], t[keep], surf.src, 30)
    scored = []
    for Rk, tk in zip(R, t):
        if _is_identity(surf, Rk, tk, crit):
            continue
        q = _screen_q(surf, Rk, tk, crit)
        if q <= _screen_limit(surf, crit):
            scored.append((q, Rk, tk))
    scored.sort(key=lambda x: x[0])
    members: list[_Member] = []
    tried: list[tuple[np.ndarray, np.ndarray]] = []
    for _, Rk, tk in scored:
        if any(_displacement(surf, Rk, tk, Ru, tu) < crit.same for Ru, tu in tried):
            continue
        axis, _ = _axis_angle(Rk)
        if any(abs(abs(axis @ ca.axis) - 1.0) < 1e-3 for ca in continuous):
            continue  # a rotation about a continuous axis
        tried.append((Rk, tk))
        m = _verify(surf, Rk, tk, crit)
        if m is None:
            continue
        members.append(m)
        if m.order == 0 or m.order > max_order:
            ca = _test_continuous(surf, m.axis, _fixed_point(m.R, m.t, surf.centre), crit)
            if ca is not None:
                continuous.append(ca)
    return members


def _test_continuous(surf: _Surface, a: np.ndarray, p: np.ndarray, crit: _Criterion) -> ContinuousAxis | None:
    """A continuous axis along a through p, when rotations by the test angles all pass: the
    idealized axis first, then (a, p) as given, then the axis refined by ICP of those rotations."""
    ang = np.array(CONTINUOUS_TEST_ANGLES)
    a = _canonical_axis(a)
    options = [(_ideal_axis(a), None), (a, p)]
    tried: list[tuple[np.ndarray, np.ndarray]] = []
    best = None
    for k in range(3):
        if k == 2:  # refine: a scan's inertia axis may be a few degrees off
            if best is not None:
                break
            Rs = axis_angle_to_matrix(a, ang)
            Rr, tr = _icp(surf, Rs, p[None] - np.einsum("bij,j->bi", Rs, p), surf.src, 30)
            dirs = [_axis_angle(Rk)[0] for Rk in Rr]
            dirs = [d if d @ a > 0 else -d for d in dirs]
            a2 = _canonical_axis(np.mean(dirs, axis=0))
            p2 = np.mean([_fixed_point(Rk, tk, p) for Rk, tk in zip(Rr, tr)], axis=0)
            options.append((a2, p2))
        axis, point = options[k]
        point = _ideal_point(p, axis) if point is None else point - (point @ axis) * axis
        if any(np.abs(axis - ta).max() < 1e-12 and np.abs(point - tp).max() < 1e-9 for ta, tp in tried):
            continue
        tried.append((axis, point))
        Ts = [_rotation(axis, float(x), point) for x in ang]
        if not all(_screen_ok(surf, Rk, tk, crit) for Rk, tk in Ts):
            continue
        res = [_residual(surf, Rk, tk, crit) for Rk, tk in Ts]
        worst = (max(r[0] for r in res), max(r[1] for r in res), max(r[2] for r in res))
        if worst[1] <= crit.tol and (best is None or worst[1] < best[2][1] - 0.01 * crit.tol):
            best = (axis, point, worst)
            if crit.quantile >= 1.0:
                break  # CAD: the first (most ideal) passing axis
    if best is None:
        return None
    axis, point, worst = best
    return ContinuousAxis(axis=axis, offset=point, residual_max=worst[0], residual_q=worst[1],
                          residual_median=worst[2])


def _close_group(surf: _Surface, members: list[_Member], crit: _Criterion, notes: list[str],
                 max_size: int = 200) -> list[_Member]:
    """The members closed under composition (identity excluded); products that fail the
    tolerance even after ICP are left out and noted."""
    group = list(members)
    failed: list[tuple[np.ndarray, np.ndarray]] = []

    def known(R: np.ndarray, t: np.ndarray) -> bool:
        return (_is_identity(surf, R, t, crit) or any(_displacement(surf, R, t, g.R, g.t) < crit.same for g in group)
                or any(_displacement(surf, R, t, Rf, tf) < crit.same for Rf, tf in failed))

    changed = True
    while changed and len(group) < max_size:
        changed = False
        for g1 in list(group):
            for g2 in list(group):
                R, t = g1.R @ g2.R, g1.R @ g2.t + g1.t
                if known(R, t):
                    continue
                m = _verify(surf, R, t, crit)
                if m is None:
                    Rr, tr = _icp(surf, R[None], t[None], surf.src, 30)
                    if not known(Rr[0], tr[0]):
                        m = _verify(surf, Rr[0], tr[0], crit)
                if m is None:
                    failed.append((R, t))
                    continue
                group.append(m)
                changed = True
    if failed:
        notes.append(f"{len(failed)} product(s) of accepted symmetries fail the tolerance and are left out")
    return group


def _flip_across(surf: _Surface, ca: ContinuousAxis, crit: _Criterion) -> _Member | None:
    """A half-turn perpendicular to the continuous axis (about the coordinate axis nearest to
    it, through the axis at the centroid's height), when one passes."""
    a = ca.axis
    f = None
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        f = e - (e @ a) * a
        if np.linalg.norm(f) > 0.5:
            break
    f = _ideal_axis(f / np.linalg.norm(f))
    p = ca.offset + ((surf.centre - ca.offset) @ a) * a
    p[np.abs(p) < 1e-6] = 0.0
    R, t = _rotation(f, math.pi, p)
    m = _verify(surf, R, t, crit)
    if m is None and _screen_ok(surf, R, t, crit, loose=3.0):
        Rr, tr = _icp(surf, R[None], t[None], surf.src, 30)
        m = _verify(surf, Rr[0], tr[0], crit)
    return m


def find_symmetries(
    mesh: trimesh.Trimesh,
    tol_mm: float = TOL_MM,
    scan_tol: float | None = None,
    scan_quantile: float = SCAN_QUANTILE,
    max_order: int = 12,
    grid_step_deg: float = 7.5,
    degenerate_gap: float | None = None,
    n_random: int = 200,
    n_dense: int = 20000,
    n_src: int = 300,
    n_probe_vertices: int = 6000,
    n_probe_samples: int = 2000,
    seed: int = 0,
) -> SymmetryResult:
    """Estimate the discrete and continuous symmetries of a model (method: module doc).

    Args:
        mesh: the model, vertices in mm (e.g. from ``evaluation.bop.load_model``).
        tol_mm: tolerance (mm). CAD models (``scan_tol`` None): the max. surface distance
            of an accepted transform.
        scan_tol: None for CAD models. For scans (noisy surfaces), the relative tolerance:
            a transform is accepted when the ``scan_quantile`` of its surface distances is
            <= max(tol_mm, scan_tol x diameter). ``SCAN_TOL`` (0.04) accepts the BOP
            symmetries of the LM-O scans and none of their near-symmetries.
        scan_quantile: quantile of the surface distances compared with the scan tolerance.
        max_order: an accepted rotation of higher order (or of an angle 2 pi k / n with no
            n <= MAX_ORDER) makes its axis a candidate continuous axis.
        grid_step_deg: step (deg) of the start rotations about and across a degenerate axis.
        degenerate_gap: relative gap of equal principal moments (default DEGENERATE_GAP,
            four times that for scans).
        n_random: random start rotations added when all three moments are equal.
        n_dense: surface samples the ICP aligns to (kd-tree).
        n_src: surface samples ICP moves.
        n_probe_vertices: at most this many vertices (a fixed random subset of larger
            meshes) enter the exact residual, with ``n_probe_samples`` surface samples.
        n_probe_samples: surface samples in the exact residual.
        seed: seed of all sampling: the same input gives the same output.

    Returns:
        The symmetries in BOP's convention with their residuals (mm).

    Raises:
        ValueError: bad tolerances, or a mesh without a face of non-zero area.
    """
    if not tol_mm > 0 or (scan_tol is not None and not scan_tol >= 0) or not 0 < scan_quantile <= 1:
        raise ValueError("tol_mm must be > 0, scan_tol >= 0 and scan_quantile in (0, 1]")
    surf = _prepare(mesh, n_dense, n_src, n_probe_vertices, n_probe_samples, seed)
    scan = scan_tol is not None
    tol = max(tol_mm, scan_tol * surf.diameter) if scan else tol_mm
    crit = _Criterion(tol=tol, quantile=scan_quantile if scan else 1.0, same=max(2.0 * tol, 0.01 * surf.diameter))
    gap = degenerate_gap if degenerate_gap is not None else DEGENERATE_GAP * (2.0 if scan else 1.0)
    _, V, case, unique = principal_axes(surf.moments, gap)
    notes: list[str] = []

    continuous: list[ContinuousAxis] = []
    if case == "pair":
        ca = _test_continuous(surf, V[:, unique], surf.centre, crit)
        if ca is not None:
            continuous.append(ca)
    members: list[_Member] = []
    if not continuous:
        members = _search(surf, _starts(V, case, unique, grid_step_deg, n_random, seed), crit, max_order,
                          continuous)
    if len(continuous) > 1:
        notes.append("continuous about several axes (sphere-like): BOP's discretization cannot combine them")

    if continuous:
        ca = continuous[0]
        flip = _flip_across(surf, ca, crit)
        discrete = [flip.public()] if flip is not None else []
        others = [m for m in members if abs(abs(m.axis @ ca.axis) - 1) > 1e-3
                  and not (abs(m.axis @ ca.axis) < 1e-3 and abs(m.angle - math.pi) < 1e-3)]
        if others:
            notes.append(f"{len(others)} accepted rotation(s) neither about nor across the continuous axis")
        order = 1 + len(discrete)
    else:
        group = _close_group(surf, members, crit, notes)
        group.sort(key=lambda m: (m.order == 0, m.order, m.angle, tuple(-m.axis)))
        discrete = [m.public() for m in group]
        order = len(discrete) + 1
    return SymmetryResult(discrete=discrete, continuous=continuous, group_order=order, centre=surf.centre,
                          diameter=surf.diameter, tolerance_mm=crit.tol, quantile=crit.quantile,
                          inertia_case=case, notes=notes)


def model_symmetries(mesh: trimesh.Trimesh, **kwargs) -> tuple[ModelInfo, SymmetryResult]:
    """The models_info entry of a mesh with its estimated symmetries.

    Args:
        mesh: the model (mm).
        **kwargs: passed to :func:`find_symmetries`.

    Returns:
        ``evaluation.bop.ModelInfo`` (as ``compute_model_info`` gives it, symmetries set)
        and the full result.
    """
    res = find_symmetries(mesh, **kwargs)
    return res.apply_to(compute_model_info(mesh.vertices)), res


def compare_annotation(res: SymmetryResult, info: ModelInfo, points: np.ndarray) -> tuple[int, int]:
    """How a result differs from an annotation, as sets of transforms.

    Two discrete transforms are the same when they move ``points`` at most
    max(2 x tolerance, 1 % of the diameter) apart; two continuous axes when they are
    parallel within 1 degree and pass within that distance at the centroid. With a shared
    continuous axis, discrete transforms are compared modulo its rotations (whether there
    is a half-turn across it).

    Args:
        res: what :func:`find_symmetries` found.
        info: the annotation (e.g. from ``models_info.json``).
        points: (n, 3) model points (mm), e.g. its vertices.

    Returns:
        (annotated symmetries not found, found symmetries not annotated).
    """
    pts = np.asarray(points, np.float64)
    same = max(2.0 * res.tolerance_mm, 0.01 * res.diameter)
    c = res.centre

    def line_close(a1: np.ndarray, o1: np.ndarray, a2: np.ndarray, o2: np.ndarray) -> bool:
        a1, a2 = a1 / np.linalg.norm(a1), a2 / np.linalg.norm(a2)
        if np.linalg.norm(np.cross(a1, a2)) > math.sin(math.radians(1.0)):
            return False
        p1, p2 = o1 + ((c - o1) @ a1) * a1, o2 + ((c - o2) @ a2) * a2
        return bool(np.linalg.norm(p1 - p2) < same)

    found_c = [(x.axis, x.offset) for x in res.continuous]
    ann_c = [(s.axis, s.offset) for s in info.symmetries_continuous]
    missing = sum(not any(line_close(*a, *f) for f in found_c) for a in ann_c)
    extra = sum(not any(line_close(*f, *a) for a in ann_c) for f in found_c)
    found_d, ann_d = res.transforms, info.symmetries_discrete
    if found_c and ann_c and not missing and not extra:
        axis = found_c[0][0] / np.linalg.norm(found_c[0][0])

        def has_flip(Ts: np.ndarray) -> bool:
            return any(float(axis @ T[:3, :3] @ axis) < -0.99 for T in Ts)

        flip_f, flip_a = has_flip(found_d), has_flip(ann_d)
        return missing + int(flip_a and not flip_f), extra + int(flip_f and not flip_a)

    def close(T1: np.ndarray, T2: np.ndarray) -> bool:
        return float(np.linalg.norm(pts @ (T1[:3, :3] - T2[:3, :3]).T + (T1[:3, 3] - T2[:3, 3]), axis=1).max()) < same

    missing += sum(not any(close(A, F) for F in found_d) for A in ann_d)
    extra += sum(not any(close(F, A) for A in ann_d) for F in found_d)
    return missing, extra


# --- models folders: ``evaluate symmetries`` ------------------------------------------------------

_PLY = re.compile(r"^obj_(\d{6})\.ply$")


def select_models(models_dir: str | Path, obj_ids: list[int] | None = None) -> list[int]:
    """The object ids of a BOP models folder to annotate.

    Args:
        models_dir: folder with ``models_info.json`` and ``obj_OBJID.ply`` files.
        obj_ids: a subset (None: all): ids of ``models_info.json`` or of a PLY file.

    Returns:
        sorted ids.

    Raises:
        FormatError: no folder, a missing or invalid ``models_info.json``, an unknown id.
    """
    d = Path(models_dir)
    if not d.is_dir():
        raise FormatError(d, None, "models folder not found")
    path = d / "models_info.json"
    infos = read_models_info(path)
    known = sorted(set(infos) | {int(m.group(1)) for p in d.iterdir() if (m := _PLY.match(p.name))})
    if not obj_ids:
        return known
    unknown = [i for i in obj_ids if i not in known]
    if unknown:
        raise FormatError(path, str(unknown[0]), f"unknown object id {unknown[0]} (--obj-ids; ids with an entry or "
                                                 f"a PLY file here: {', '.join(map(str, known))})")
    return sorted(set(obj_ids))


def annotate_model(models_dir: str | Path, obj_id: int, **kwargs) -> tuple[SymmetryResult, trimesh.Trimesh]:
    """Symmetries of ``models_dir/obj_OBJID.ply``.

    Args:
        models_dir: BOP models folder.
        obj_id: object id.
        **kwargs: passed to :func:`find_symmetries`.

    Returns:
        the result and the loaded mesh (mm).

    Raises:
        FormatError: a missing, unreadable or degenerate mesh (the message names the file).
    """
    path = model_path(models_dir, obj_id)
    mesh = load_model(path)
    try:
        return find_symmetries(mesh, **kwargs), mesh
    except ValueError as e:
        raise FormatError(path, "face", str(e)) from None


def update_models_info(models_dir: str | Path, results: dict[int, SymmetryResult],
                       vertices: dict[int, np.ndarray] | None = None) -> Path:
    """Write the symmetries of ``results`` into ``models_dir/models_info.json``, atomically.

    Each listed object's ``symmetries_discrete`` and ``symmetries_continuous`` are replaced
    (removed when none was found); every other field and object is kept as it is. An
    object without an entry gets one from ``compute_model_info`` of ``vertices[obj_id]``
    (or of its PLY file).

    Args:
        models_dir: BOP models folder.
        results: {obj_id: result}.
        vertices: {obj_id: (n, 3) mm} for objects without an entry (optional).

    Returns:
        the path written.

    Raises:
        FormatError: a missing or invalid ``models_info.json`` or model.
    """
    path = Path(models_dir) / "models_info.json"
    read_models_info(path)  # validates
    raw = load_json(path)
    keys = {int(k): k for k in raw}
    for obj_id, res in sorted(results.items()):
        key = keys.get(obj_id, str(obj_id))
        if key in raw:
            entry = dict(raw[key])
        else:
            v = (vertices or {}).get(obj_id)
            v = load_model(model_path(models_dir, obj_id)).vertices if v is None else v
            entry = info_to_json(compute_model_info(v))
        entry.pop("symmetries_discrete", None)
        entry.pop("symmetries_continuous", None)
        entry.update(res.models_info_fields())
        raw[key] = entry
    write_json(path, raw)
    return path


def describe(obj_id: int, res: SymmetryResult, seconds: float | None = None) -> list[str]:
    """Human-readable lines of a result: a summary, one line per symmetry (angles in deg,
    residuals in mm) and the models_info fields as JSON."""
    q = "max" if res.quantile >= 1.0 else f"q{res.quantile * 100:g}"
    head = (f"obj {obj_id}: {len(res.discrete)} discrete, {len(res.continuous)} continuous "
            f"(diameter {res.diameter:.1f} mm, accepted: {q} <= {res.tolerance_mm:.3g} mm")
    lines = [head + (f", {seconds:.2f} s)" if seconds is not None else ")")]
    def residual(s: DiscreteSymmetry | ContinuousAxis) -> str:
        return f"residual max {s.residual_max:.3f} mm" + (f", {q} {s.residual_q:.3f} mm" if q != "max" else "")

    for d in res.discrete:
        fold = f"{d.order}-fold" if d.order else "rotation"
        lines.append(f"  discrete   {fold:>8} {math.degrees(d.angle):6.1f} deg about {_vec(d.axis)}  {residual(d)}")
    for c in res.continuous:
        lines.append(f"  continuous axis {_vec(c.axis)} offset {_vec(c.offset, 3)} mm  {residual(c)}")
    for n in res.notes:
        lines.append(f"  note: {n}")
    fields = {k: [_rounded(x) for x in v] for k, v in res.models_info_fields().items()}
    lines.append(f'  "{obj_id}": ' + json.dumps(fields))  # rounded to 1e-6 here; full precision in files
    return lines


def _rounded(x: list | dict) -> list | dict:
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    return [round(float(v), 6) + 0.0 for v in x]


def _vec(v: np.ndarray, digits: int = 4) -> str:
    return "[" + ", ".join(f"{x:.{digits}f}" for x in _clean(np.round(v, digits))) + "]"


__all__ = [
    "CONTINUOUS_TEST_ANGLES",
    "DEGENERATE_GAP",
    "SCAN_QUANTILE",
    "SCAN_TOL",
    "TOL_MM",
    "ContinuousAxis",
    "DiscreteSymmetry",
    "MeshDistance",
    "SymmetryResult",
    "annotate_model",
    "compare_annotation",
    "describe",
    "diameter",
    "find_symmetries",
    "icp_refine",
    "model_symmetries",
    "principal_axes",
    "select_models",
    "surface_distances",
    "surface_moments",
    "update_models_info",
]
