"""Exact depth and instance-mask rasterizer on the CPU (numba), without OpenGL.

:class:`CpuRenderer` has the API and conventions of ``benchmarks.gl_render.Renderer``
(they share :class:`RendererBase`, defined here with the checks and the image-rectangle
logic, so that importing this module never loads OpenGL):

- Units: mm for vertices, translations and depth; px for image coordinates.
- Camera: OpenCV pinhole, x_c = R x_m + t, ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
- Pixel (x, y) samples the ray through (u, v) = (x + 0.5, y + 0.5), direction
  d = ((u - cx - s (v - cy) / fy) / fx, (v - cy) / fy, 1) in the camera frame.
- Depth is camera-space z, 0 where nothing is hit; surfaces with z < clip_near or
  z > clip_far are clipped; both sides of every triangle are drawn; nearest wins.

Guarantees:

- Coverage: a pixel centre is covered when the three edge functions of a triangle are
  all of one strict sign, or 0 on a top-left edge; the two triangles of a shared edge
  compute exactly negated values, so a centre on it is covered by exactly one of them
  (no cracks, no double coverage, in either winding).
- Depth: the triangle plane's camera z along the pixel ray (perspective-correct
  barycentrics: the ray-plane intersection, not an approximation), z-buffer in float64,
  float32 on output. Instances: the lowest object index among the fragments at the
  minimum depth (as GL's depth test GL_LESS).
- Clipping: triangles crossing the near plane are cut to their part at z >= clip_near;
  fragments beyond clip_far are dropped; the faces of a cut edge share its crossing
  point bit for bit.
- Back-face culling, a speed-up only, is used only where it cannot change the image:
  on meshes that are watertight (after merging identical vertex positions) and
  orientable, checked once in :meth:`CpuRenderer.add_model` (an inconsistently wound
  mesh, as LM-O objects 5 and 10, gets culling signs from a re-winding of its merged
  copy, its faces unchanged), in renders where every vertex lies at z >= clip_near, and
  never on faces within a relative 1e-9 of edge-on, on self-intersecting faces or on
  faces whose inner side can border the outside (winding number 0). Finding
  self-intersections needs pymeshlab (the ``eval-extra`` or ``datagen`` extra) and runs
  on meshes of up to MAX_SELF_INTERSECTION_FACES faces; without it, or above that, no
  face of the mesh is culled: the same images, rendered more slowly.
- Determinism: images are bit-identical to the vectorized numpy reference rasterizer in
  ``tests/evaluation/test_render.py`` (the kernels repeat its float64 operations one for
  one) and do not depend on the machine (numba contracts no a * b + c into an FMA
  without fastmath).

Method: numba kernels (``@njit(cache=True, nogil=True)``), float64 throughout; per mesh
and render three passes: vertices (one vectorized pass: camera frame, pixel-index
coordinates (U, V) = (u - 0.5, v - 0.5), 1 / z and integer box codes, ceil / floor of
U and V +- 1e-6 px clipped to the rectangle asked for), faces (one branch-free pass
listing those with a pixel centre in their box that are not culled), then coverage and
depth of the listed triangles at each pixel centre of their box. A mesh reaching
z < clip_near or z > clip_far takes another face loop (``_clipped``). Kernels are
compiled on first use and cached on disk (``__pycache__`` beside this file, or
``NUMBA_CACHE_DIR``) while this file is unchanged. Compile and render times, and the
agreement with the GL renderer, are in ``benchmarks/README.md`` (``render_speed.py``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

__all__ = ["CpuRenderer", "Rect", "RendererBase"]

Rect = tuple[int, int, int, int]
"""Pixel rectangle ``(x0, y0, x1, y1)``: columns x0..x1-1, rows y0..y1-1 (top-left origin)."""

_EPS_PX = 1e-6  # slack (px) of the candidate boxes; the edge functions decide exactly


def _as_matrix(a, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``a`` as a finite float64 array of ``shape`` (a (3,1) t is accepted as (3,))."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {shape}") from None
    if shape == (3,) and arr.shape == (3, 1):
        arr = arr[:, 0]
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinity")
    return arr


def check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Check a triangle mesh.

    Args:
        vertices: (n, 3) vertex positions, mm, n > 0.
        faces: (m, 3) vertex indices, m > 0.

    Returns:
        The vertices as float64 and the faces.

    Raises:
        ValueError: wrong shapes, non-finite vertices or out-of-range indices.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"vertices must have shape (n, 3) with n > 0, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or infinity")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"faces must have shape (m, 3) with m > 0, got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"faces must be integer indices in [0, {len(v)})")
    return v, f


def mesh_bounds(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex-hull vertices and bounding-box corners of a vertex set.

    Args:
        v: (n, 3) vertices, mm.

    Returns:
        (k, 3) hull vertices (all of ``v`` when degenerate) and (8, 3) box corners, mm.
    """
    try:
        hull = v[ConvexHull(v).vertices] if len(v) > 8 else v
    except (QhullError, ValueError):  # flat or degenerate: all vertices bound it too
        hull = v
    lo, hi = v.min(axis=0), v.max(axis=0)
    corners = np.array([[(lo, hi)[(i >> a) & 1][a] for a in range(3)] for i in range(8)])
    return hull, corners


class RendererBase:
    """Checks, image rectangles and the public render calls shared by both backends.

    A subclass stores meshes with ``hull`` and ``corners`` (see :func:`mesh_bounds`) in
    ``self._meshes`` and implements ``_draw(items, K, rect, want_inst)``, which returns
    the (h, w) float32 depth crop of ``rect`` and, when asked, its (h, w) int32 instance
    crop (else None). Items of ``_draw`` whose mesh is None are skipped.
    """

    def __init__(self, width: int, height: int, clip_near: float = 10.0, clip_far: float = 10000.0):
        if int(width) != width or int(height) != height or width < 1 or height < 1:
            raise ValueError(f"width and height must be positive integers, got {width}x{height}")
        if not (0 < clip_near < clip_far < math.inf):
            raise ValueError(f"need 0 < clip_near < clip_far < inf, got {clip_near}, {clip_far}")
        self.width, self.height = int(width), int(height)
        self.clip_near, self.clip_far = float(clip_near), float(clip_far)
        self._meshes: dict = {}

    def _draw(self, items: list, K: np.ndarray, rect: Rect, want_inst: bool):
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Free the meshes (idempotent)."""
        self._meshes.clear()

    def has_model(self, obj_id: int) -> bool:
        """True when a mesh was added under ``obj_id``."""
        return obj_id in self._meshes

    # -- checks and geometry -------------------------------------------------------

    def _mesh(self, obj_id: int):
        try:
            return self._meshes[obj_id]
        except (KeyError, TypeError):
            raise KeyError(f"unknown obj_id {obj_id!r}: add it with add_model first") from None

    def _check_K(self, K) -> np.ndarray:
        K = _as_matrix(K, (3, 3), "K")
        if K[1, 0] != 0 or not np.array_equal(K[2], [0, 0, 1]) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError("K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        return K

    def _rect(self, mesh, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> Rect | None:
        """Conservative pixel rectangle that can contain the rendered mesh, or None."""
        return self._rects([(mesh, R, t)], K)[0]

    def _near_cut(self, mesh, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(k, 3) camera points bounding the visible part of a mesh that crosses the near
        plane: its box corners in front and the crossings of every front-back corner pair."""
        n = self.clip_near
        c = mesh.corners @ R.T + t
        front, back = c[c[:, 2] >= n], c[c[:, 2] < n]
        a = ((n - back[:, None, 2]) / (front[None, :, 2] - back[:, None, 2]))[..., None]
        cross = back[:, None] + a * (front[None] - back[:, None])
        pts = np.concatenate([front, cross.reshape(-1, 3)])
        pts[:, 2] = np.maximum(pts[:, 2], n)
        return pts

    def _rects(self, items: list, K: np.ndarray) -> list[Rect | None]:
        """:meth:`_rect` of each ``(mesh, R, t)`` item, batched over the items of each hull
        size (a hull that crosses the near plane is replaced by :meth:`_near_cut`'s points)."""
        rects: list[Rect | None] = [None] * len(items)
        groups: dict[int, list[int]] = {}
        for i, (m, _, _) in enumerate(items):
            groups.setdefault(len(m.hull), []).append(i)
        n, W, H = self.clip_near, self.width, self.height

        def uv(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return ((K[0, 0] * pts[..., 0] + K[0, 1] * pts[..., 1]) / pts[..., 2] + K[0, 2],
                    K[1, 1] * pts[..., 1] / pts[..., 2] + K[1, 2])

        for idx in groups.values():
            pts = (np.stack([items[i][0].hull for i in idx]) @ np.stack([items[i][1] for i in idx]).transpose(0, 2, 1)
                   + np.stack([items[i][2] for i in idx])[:, None])
            zmin, zmax = pts[..., 2].min(1), pts[..., 2].max(1)
            live = (zmax >= n) & (zmin <= self.clip_far)  # else wholly clipped
            u, v = uv(pts)
            bounds = np.stack([u.min(1), u.max(1), v.min(1), v.max(1)], 1)
            for j in np.flatnonzero(live & (zmin < n)):
                uc, vc = uv(self._near_cut(*items[idx[j]]))
                bounds[j] = uc.min(), uc.max(), vc.min(), vc.max()
            # Pixel x is covered only if u_min <= x + 0.5 <= u_max; keep one pixel of margin.
            lim = np.array([W, W, H, H]) + 2.0
            b = np.clip(bounds, -2.0, lim)
            x0, y0 = np.maximum(np.floor(b[:, [0, 2]]) - 1, 0).T
            x1, y1 = np.minimum(np.ceil(b[:, [1, 3]]) + 1, [W, H]).T
            for j, i in enumerate(idx):
                if live[j] and x0[j] < x1[j] and y0[j] < y1[j]:
                    rects[i] = (int(x0[j]), int(y0[j]), int(x1[j]), int(y1[j]))
        return rects

    def _prepare(self, objects: Sequence, K) -> tuple[np.ndarray, list]:
        """Checked K and [(mesh, R, t), ...]; raises KeyError / ValueError."""
        K = self._check_K(K)
        items = []
        for i, obj in enumerate(objects):
            try:
                obj_id, R, t = obj
            except (TypeError, ValueError):
                raise ValueError(f"objects[{i}] must be a tuple (obj_id, R, t)") from None
            mesh = self._mesh(obj_id)
            tag = "" if len(objects) == 1 else f"objects[{i}]: "
            items.append((mesh, _as_matrix(R, (3, 3), f"{tag}R"), _as_matrix(t, (3,), f"{tag}t")))
        return K, items

    # -- rendering -----------------------------------------------------------------

    def roi(self, obj_id: int, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> Rect | None:
        """Pixel rectangle that the object can cover.

        Conservative: it holds every rendered pixel, with up to about one pixel of margin.

        Args:
            obj_id: an added model.
            R: (3, 3) model-to-camera rotation.
            t: (3,) model-to-camera translation, mm.
            K: (3, 3) intrinsic matrix, px.

        Returns:
            ``(x0, y0, x1, y1)`` (see :data:`Rect`), or None when it covers no pixel.
        """
        K, [(mesh, R, t)] = self._prepare([(obj_id, R, t)], K)
        return self._rect(mesh, R, t, K)

    def render_depth_roi(
        self, obj_id: int, R: np.ndarray, t: np.ndarray, K: np.ndarray
    ) -> tuple[np.ndarray, tuple[int, int]]:
        """Depth of one object cropped to the rectangle it can cover.

        Args:
            obj_id: an added model.
            R: (3, 3) model-to-camera rotation.
            t: (3,) model-to-camera translation, mm.
            K: (3, 3) intrinsic matrix, px.

        Returns:
            ``(depth_crop, (x0, y0))``: depth_crop (h, w) float32 z in mm (0 where the
            object is absent) equals ``full[y0:y0+h, x0:x0+w]`` of the full-frame render,
            which is 0 elsewhere. An invisible object gives a (0, 0) crop at (0, 0).

        Raises:
            KeyError: unknown ``obj_id``.
            ValueError: malformed R, t or K.
        """
        K, [(mesh, R, t)] = self._prepare([(obj_id, R, t)], K)
        rect = self._rect(mesh, R, t, K)
        if rect is None:
            return np.zeros((0, 0), np.float32), (0, 0)
        depth, _ = self._draw([(mesh, R, t)], K, rect, want_inst=False)
        return np.ascontiguousarray(depth), (rect[0], rect[1])

    def render_depth(
        self, obj_id: int, R: np.ndarray, t: np.ndarray, K: np.ndarray, roi: bool = True
    ) -> np.ndarray:
        """Full-frame z-depth of one object.

        Args:
            obj_id: an added model.
            R: (3, 3) model-to-camera rotation.
            t: (3,) model-to-camera translation, mm.
            K: (3, 3) intrinsic matrix, px.
            roi: rasterize only the rectangle the object can cover (bit-identical to
                ``roi=False``, the whole frame).

        Returns:
            (H, W) float32 z in mm, 0 where the object is absent.

        Raises:
            KeyError: unknown ``obj_id``.
            ValueError: malformed R, t or K.
        """
        if not roi:
            K, items = self._prepare([(obj_id, R, t)], K)
            depth, _ = self._draw(items, K, (0, 0, self.width, self.height), want_inst=False)
            return np.ascontiguousarray(depth)
        full = np.zeros((self.height, self.width), np.float32)
        crop, (x0, y0) = self.render_depth_roi(obj_id, R, t, K)
        full[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]] = crop
        return full

    def render_instances(
        self, objects: Sequence[tuple[int, np.ndarray, np.ndarray]], K: np.ndarray, roi: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """One render of a scene of several objects, with nearest-surface ownership.

        Args:
            objects: ``(obj_id, R (3, 3), t (3,) mm)`` per object, model to camera.
            K: (3, 3) intrinsic matrix, px.
            roi: rasterize only the union of the objects' rectangles (bit-identical to
                ``roi=False``).

        Returns:
            ``(depth, inst)``: depth (H, W) float32 z in mm of the nearest surface (0 on
            background); inst (H, W) int32 index into ``objects`` of the object that owns
            the pixel, -1 on background. Visible masks ``inst == i`` never overlap.

        Raises:
            KeyError: an unknown obj_id.
            ValueError: malformed objects or K.
        """
        K, items = self._prepare(list(objects), K)
        H, W = self.height, self.width
        if not roi:
            depth_v, inst_v = self._draw(items, K, (0, 0, W, H), want_inst=True)
            return np.ascontiguousarray(depth_v), np.ascontiguousarray(inst_v)
        depth, inst = np.zeros((H, W), np.float32), np.full((H, W), -1, np.int32)
        rects = self._rects(items, K)
        if all(r is None for r in rects):
            return depth, inst
        pairs = zip(items, rects, strict=True)
        items = [(m if r is not None else None, R, t) for (m, R, t), r in pairs]
        b = np.array([r for r in rects if r is not None])
        x0, y0, x1, y1 = (int(v) for v in (*b[:, :2].min(0), *b[:, 2:].max(0)))
        depth[y0:y1, x0:x1], inst[y0:y1, x0:x1] = self._draw(items, K, (x0, y0, x1, y1), True)
        return depth, inst


# -- the CPU backend -------------------------------------------------------------------


@dataclass
class _CpuMesh:
    vt: np.ndarray  # (3, n) float64 mm: vertex coordinates, one contiguous row per axis
    faces: np.ndarray  # (m, 3) int32: vertex indices, in the order and winding given
    hull: np.ndarray  # (k, 3) float64 mm: convex-hull vertices
    corners: np.ndarray  # (8, 3) float64 mm: bounding-box corners
    # Back-face culling data, None unless the mesh is closed and orientable: rows of the
    # outward normal (V1 - V0) x (V2 - V0) (0 if undetermined), its offset normal . V0 and
    # the slack 1e-9 |normal| (only clear back faces are culled).
    cull: np.ndarray | None = None  # (m, 5) float64; rows of 0: never culled
    radius: float = 0.0  # max |vertex| (mm)


@njit(cache=True, nogil=True)
def _flip_parity(m: int, pairs: np.ndarray, odd: np.ndarray):
    """Faces to flip for a consistent winding: BFS over the face graph ``pairs`` (p, 2),
    flipping a face when its parent is flipped XOR the pair runs its shared edge the same
    way (``odd``), as trimesh.repair.fix_winding does. Returns (flip (m,) bool, ok), ok
    False when no flip set is consistent (a non-orientable surface)."""
    deg = np.zeros(m + 1, np.int64)
    for k in range(pairs.shape[0]):
        deg[pairs[k, 0] + 1] += 1
        deg[pairs[k, 1] + 1] += 1
    ptr = np.cumsum(deg)
    fill = ptr[:-1].copy()
    nbr = np.empty(2 * pairs.shape[0], np.int64)
    par = np.empty(2 * pairs.shape[0], np.bool_)
    for k in range(pairs.shape[0]):
        for a, b in ((pairs[k, 0], pairs[k, 1]), (pairs[k, 1], pairs[k, 0])):
            nbr[fill[a]] = b
            par[fill[a]] = odd[k]
            fill[a] += 1
    flip = np.zeros(m, np.bool_)
    seen = np.zeros(m, np.bool_)
    queue = np.empty(m, np.int64)
    for root in range(m):
        if seen[root]:
            continue
        seen[root] = True
        queue[0], head, tail = root, 0, 1
        while head < tail:
            a = queue[head]
            head += 1
            for j in range(ptr[a], ptr[a + 1]):
                b = nbr[j]
                if not seen[b]:
                    seen[b] = True
                    flip[b] = flip[a] ^ par[j]
                    queue[tail] = b
                    tail += 1
    for k in range(pairs.shape[0]):
        if flip[pairs[k, 0]] ^ flip[pairs[k, 1]] != odd[k]:
            return flip, False
    return flip, True


def _winding_flips(tm) -> np.ndarray | None:
    """(m,) bool: the faces of the watertight trimesh ``tm`` to reverse so that its
    winding is consistent (face order kept), or None if it is not orientable.

    The result of trimesh.repair.fix_winding (up to flipping a whole component), without
    its per-face-pair Python loop (timed in benchmarks/README.md)."""
    pairs, edges = tm.face_adjacency, tm.face_adjacency_edges
    p, q = edges[:, 0:1], edges[:, 1:2]

    def runs_p_to_q(rows):
        return ((rows == p) & (np.roll(rows, -1, axis=1) == q)).any(axis=1)

    odd = runs_p_to_q(tm.faces[pairs[:, 0]]) == runs_p_to_q(tm.faces[pairs[:, 1]])
    flip, ok = _flip_parity(len(tm.faces), np.ascontiguousarray(pairs, np.int64), odd)
    return flip if ok else None


#: Largest mesh (faces) whose self-intersections are searched for culling (memory grows
#: with the faces; a larger mesh is drawn unculled).
MAX_SELF_INTERSECTION_FACES = 2_000_000


def _winding_number(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, w: np.ndarray, q) -> float:
    """Generalized winding number at point q of the triangles (p0, p1, p2) (k, 3) each,
    weighted by w (k,) (+1 / -1: orientation; 0: left out); Van Oosterom-Strackee."""
    a, b, c = p0 - q, p1 - q, p2 - q
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    dots = (np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
            + np.einsum("ij,ij->i", c, a) * lb)
    return float(w @ np.arctan2(det, la * lb * lc + dots)) / (2 * np.pi)


def _exposed_backs(v: np.ndarray, f: np.ndarray, sign: np.ndarray, adj: np.ndarray) -> np.ndarray:
    """(m,) bool: faces of the closed, consistently wound mesh (v, f) (orientation sign,
    +1 / -1 outward / inward per face) whose back may be the first surface seen from a
    camera outside it, i.e. whose inner side can border the outside (winding number 0).

    Without self-intersections none can: every region inside has winding number >= 1.
    A surface that passes through itself (a fold in a scan, LM-O objects 5 and 10) is
    cut along its self-intersecting faces (these count as exposed) into patches whose
    inner side has one winding number each, measured just inside one face per patch
    (at two depths, which must agree, else the patch counts as exposed)."""
    if len(f) > MAX_SELF_INTERSECTION_FACES:  # over budget: cull nothing (same image, slower)
        return np.ones(len(f), bool)
    try:
        import pymeshlab
    except ImportError:  # the base install has no self-intersection test: cull nothing
        return np.ones(len(f), bool)

    ms = pymeshlab.MeshSet()
    try:
        ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
        ms.compute_selection_by_self_intersections_per_face()
    except pymeshlab.PyMeshLabException:  # not checked: cull nothing
        return np.ones(len(f), bool)
    bad = ms.current_mesh().face_selection_array().astype(bool)
    if not bad.any():
        return bad
    m = len(f)
    keep = ~bad[adj[:, 0]] & ~bad[adj[:, 1]]
    graph = coo_matrix((np.ones(keep.sum()), (adj[keep, 0], adj[keep, 1])), shape=(m, m))
    _, patch = connected_components(graph, directed=False)
    patch[bad | (sign == 0)] = -1
    ids = np.unique(patch[patch >= 0])
    if len(ids) > 256:  # too many to measure: cull nothing
        return np.ones(m, bool)
    p0, p1, p2 = (v[f[:, i]] for i in range(3))
    n = np.cross(p1 - p0, p2 - p0) * sign[:, None]  # outward
    area2 = np.linalg.norm(n, axis=1)
    for i in ids:
        faces = np.flatnonzero(patch == i)
        k = faces[np.argmax(area2[faces])]
        centre, inward = (p0[k] + p1[k] + p2[k]) / 3, -n[k] / area2[k]
        w = [_winding_number(p0, p1, p2, sign, centre + eps * np.sqrt(area2[k]) * inward)
             for eps in (1e-3, 1e-4)]
        if not (round(w[0]) == round(w[1]) != 0 and max(abs(x - round(x)) for x in w) < 0.1):
            bad[faces] = True
    return bad


def _orientation(v: np.ndarray, f: np.ndarray) -> np.ndarray | None:
    """(m,) +1 / -1 per face whose back face may be culled: whether its winding (as given)
    is outward / inward; 0 where it must not be (a closed component of ~0 volume, or a
    face whose back may be visible, see :func:`_exposed_backs`). None unless the mesh,
    identical vertex positions merged, is watertight and orientable. A watertight mesh
    that is not consistently wound (LM-O objects 5 and 10) is re-wound first
    (:func:`_winding_flips`); the faces themselves are not changed, only their signs."""
    import trimesh

    uniq, inv = np.unique(v, axis=0, return_inverse=True)
    fm = inv.reshape(-1)[f]
    if (fm[:, 0] == fm[:, 1]).any() or (fm[:, 1] == fm[:, 2]).any() or (fm[:, 0] == fm[:, 2]).any():
        return None  # degenerate faces: leave such meshes unculled
    tm = trimesh.Trimesh(uniq, fm, process=False)
    if not tm.is_watertight:
        return None
    flip = np.zeros(len(f), bool)
    if not tm.is_winding_consistent:
        flip = _winding_flips(tm)
        if flip is None:
            return None
        fm = np.where(flip[:, None], fm[:, ::-1], fm)
        tm = trimesh.Trimesh(uniq, fm, process=False)
        if not tm.is_winding_consistent:
            return None
    adj, m = tm.face_adjacency, len(f)
    graph = coo_matrix((np.ones(len(adj)), (adj[:, 0], adj[:, 1])), shape=(m, m))
    _, label = connected_components(graph, directed=False)
    p0, p1, p2 = (uniq[fm[:, i]] for i in range(3))
    vol6 = np.einsum("ij,ij->i", p0, np.cross(p1, p2))  # 6 x signed volume per face
    comp, scale = np.bincount(label, vol6), np.bincount(label, np.abs(vol6))
    sign = np.where(np.abs(comp) > 1e-6 * scale, np.sign(comp), 0.0)[label]
    sign[_exposed_backs(uniq, fm, sign, adj)] = 0
    return np.where(flip, -sign, sign)


# The kernel. Every expression below repeats, operation for operation and in the same
# order, the float64 arithmetic of the vectorized numpy rasterizer it replaced (kept as
# the reference in tests/evaluation/test_render.py), so that the images are bit-identical
# to it; numba does not contract a * b + c into an FMA without fastmath. error_model
# "numpy": IEEE division (1 / 0 = inf) instead of Python's ZeroDivisionError checks.
_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(inline="always", **_JIT)
def _clamp(a: float, lo: float, hi: float) -> float:
    """np.clip(a, lo, hi) for a number; NaN gives lo."""
    a = a if a > lo else lo  # noqa: FURB136 (explicit: min / max differ on NaN)
    return a if a < hi else hi  # noqa: FURB136


@njit(inline="always", **_JIT)
def _box_codes(u: float, v: float, x0: float, y0: float, x1: float, y1: float) -> int:
    """The pixel centres a vertex at (u, v) bounds, clipped to the rectangle: the first
    column / row at or right of / below it and the last at or left of / above it
    (+-_EPS_PX), as four int16 (the image is at most 32000 px wide and high) packed into
    an int64 in memory order (little-endian), so that an int64 array of codes viewed as
    int16 is an (n, 4) array of rows (xs, xe, ys, ye)."""
    m = np.int64(0xFFFF)
    return ((np.int64(_clamp(np.ceil(u - _EPS_PX), x0, x1)) & m)
            | (np.int64(_clamp(np.floor(u + _EPS_PX), x0 - 1, x1 - 1)) & m) << 16
            | (np.int64(_clamp(np.ceil(v - _EPS_PX), y0, y1)) & m) << 32
            | (np.int64(_clamp(np.floor(v + _EPS_PX), y0 - 1, y1 - 1)) & m) << 48)


@njit(**_JIT)
def _vertices(vt, R, t, K, rect, F, code) -> None:
    """Camera frame and projection of the vertices vt (3, n): rows F[0:4] = U, V (pixel-
    index space: centre of pixel x at x), 1 / z and z; code = their box codes for
    ``rect``. One pass without branches or reductions, which LLVM vectorizes."""
    x0, y0, x1, y1 = float(rect[0]), float(rect[1]), float(rect[2]), float(rect[3])
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2] - 0.5, K[1, 1], K[1, 2] - 0.5
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2])
    t0, t1, t2 = t[0], t[1], t[2]
    va, vb, vc = vt[0], vt[1], vt[2]
    U, V, W, Z = F[0], F[1], F[2], F[3]
    for k in range(va.shape[0]):
        a, b, c = va[k], vb[k], vc[k]
        x = (r00 * a + r01 * b + r02 * c) + t0
        y = (r10 * a + r11 * b + r12 * c) + t1
        z = (r20 * a + r21 * b + r22 * c) + t2
        w = 1.0 / z
        u = (fx * x + s * y) * w + cx
        v = fy * y * w + cy
        U[k], V[k], W[k], Z[k] = u, v, w, z
        code[k] = _box_codes(u, v, x0, y0, x1, y1)


@njit(**_JIT)
def _range(a, n: int) -> tuple[float, float]:
    """(min, max) of a[:n] (n >= 1), in four interleaved chains (for speed)."""
    lo0 = lo1 = lo2 = lo3 = hi0 = hi1 = hi2 = hi3 = a[0]
    k = 0
    while k + 4 <= n:
        a0, a1, a2, a3 = a[k], a[k + 1], a[k + 2], a[k + 3]
        lo0, hi0 = min(lo0, a0), max(hi0, a0)
        lo1, hi1 = min(lo1, a1), max(hi1, a1)
        lo2, hi2 = min(lo2, a2), max(hi2, a2)
        lo3, hi3 = min(lo3, a3), max(hi3, a3)
        k += 4
    for j in range(k, n):
        lo0, hi0 = min(lo0, a[j]), max(hi0, a[j])
    return min(min(lo0, lo1), min(lo2, lo3)), max(max(hi0, hi1), max(hi2, hi3))


@njit(**_JIT)
def _select(faces, box, cull, cam, thr, sel) -> int:
    """Faces with a pixel centre in their box (box (n, 4) int16 rows of vertex codes)
    that are not clear back faces (cull (m, 5) rows normal, offset, slack; (0, 5): no
    culling), in order, into sel; returns their number. Branch-free: the tests are
    unpredictable, and a mispredicted branch per face would cost more than the rest."""
    cnt, c0, c1, c2 = 0, cam[0], cam[1], cam[2]
    culled = cull.shape[0] > 0
    for k in range(faces.shape[0]):
        i0, i1, i2 = faces[k, 0], faces[k, 1], faces[k, 2]
        xs = min(min(box[i0, 0], box[i1, 0]), box[i2, 0])
        xe = max(max(box[i0, 1], box[i1, 1]), box[i2, 1])
        ys = min(min(box[i0, 2], box[i1, 2]), box[i2, 2])
        ye = max(max(box[i0, 3], box[i1, 3]), box[i2, 3])
        ok = (xs <= xe) & (ys <= ye)
        if culled:  # clear back face: the camera is on the inner side of its plane
            side = cull[k, 3] - (cull[k, 0] * c0 + cull[k, 1] * c1 + cull[k, 2] * c2)
            ok &= side <= cull[k, 4] * thr
        sel[cnt] = k
        cnt += ok
    return cnt


@njit(inline="always", **_JIT)
def _top_left(e0, e1, e2, u0, v0, u1, v1, u2, v2) -> bool:
    """Coverage of a pixel centre on an edge line or a vertex (min(e) max(e) == 0): the
    nonzero edge functions have the triangle's orientation and each zero one is a
    top-left edge (inner normal to +x, or to +y when horizontal)."""
    s = e0 + e1 + e2
    if not (s > 0 or s < 0):
        return False  # degenerate (or NaN): never covers
    sg = 1.0 if s > 0 else -1.0
    for ek, a, b in ((e0, sg * (v1 - v2), sg * (u2 - u1)),
                     (e1, sg * (v2 - v0), sg * (u0 - u2)),
                     (e2, sg * (v0 - v1), sg * (u1 - u0))):
        if not (sg * ek > 0 or (ek == 0 and (a > 0 or (a == 0 and b > 0)))):
            return False
    return True


@njit(inline="always", **_JIT)
def _triangle(u0, v0, w0, u1, v1, w1, u2, v2, w2, xs, xe, ys, ye, x0, y0,
              far_test, far, obj, zbuf, ibuf, hits) -> None:
    """Z-buffer one triangle (pixel-index coordinates u, v; w = 1 / z) over the pixel
    centres xs..xe x ys..ye (its box in the rectangle whose corner is x0, y0)."""
    want_inst, count = ibuf.shape[0] > 0, hits.shape[0] > 0
    for py in range(ys, ye + 1):
        qy0, qy1, qy2 = v0 - py, v1 - py, v2 - py
        for px in range(xs, xe + 1):
            qx0, qx1, qx2 = u0 - px, u1 - px, u2 - px
            e0 = qx1 * qy2 - qy1 * qx2  # opposite vertex 0: edge 1 -> 2
            e1 = qx2 * qy0 - qy2 * qx0
            e2 = qx0 * qy1 - qy0 * qx1
            # Inside: all three of one strict sign; 0: on an edge line or at a vertex.
            mnmx = min(min(e0, e1), e2) * max(max(e0, e1), e2)
            if not mnmx > 0 and (mnmx != 0 or not _top_left(e0, e1, e2, u0, v0, u1, v1, u2, v2)):
                continue
            z = (e0 + e1 + e2) / (e0 * w0 + e1 * w1 + e2 * w2)
            if far_test and not z <= far:
                continue
            i, j = py - y0, px - x0
            if count:
                hits[i, j] += 1
            if z < zbuf[i, j]:
                zbuf[i, j] = z
                if want_inst:
                    ibuf[i, j] = obj
            elif want_inst and z == zbuf[i, j] and obj < ibuf[i, j]:
                ibuf[i, j] = obj


@njit(inline="always", **_JIT)
def _field(code: int, j: int) -> int:
    """Field j (0..3: xs, xe, ys, ye) of packed box codes (see _box_codes)."""
    f = (code >> (16 * j)) & 0xFFFF
    return f - 65536 if f >= 32768 else f


@njit(**_JIT)
def _clipped(vt, faces, R, t, K, rect, near, far, cull, cam, thr, obj, zbuf, ibuf, hits,
             F, box, culled, far_test) -> None:
    """The face loop of :func:`_raster` for a mesh reaching z < near or z > far: faces
    wholly clipped are dropped, those crossing the near plane cut (fragments beyond far
    are dropped per pixel)."""
    x0, y0, x1, y1 = rect[0], rect[1], rect[2], rect[3]
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2] - 0.5, K[1, 1], K[1, 2] - 0.5
    U, V, W, Z = F[0], F[1], F[2], F[3]
    pu, pv, pw = np.empty(4), np.empty(4), np.empty(4)  # polygon of a cut face
    pc = np.empty((4, 4), np.int64)  # its box codes
    for k in range(faces.shape[0]):
        i0, i1, i2 = faces[k, 0], faces[k, 1], faces[k, 2]
        if culled:  # (only with every vertex at z >= near)
            side = cull[k, 3] - (cull[k, 0] * cam[0] + cull[k, 1] * cam[1] + cull[k, 2] * cam[2])
            if not side <= cull[k, 4] * thr:
                continue
        zmn = min(min(Z[i0], Z[i1]), Z[i2])
        if zmn >= near and zmn <= far:
            xs = min(min(box[i0, 0], box[i1, 0]), box[i2, 0])
            xe = max(max(box[i0, 1], box[i1, 1]), box[i2, 1])
            ys = min(min(box[i0, 2], box[i1, 2]), box[i2, 2])
            ye = max(max(box[i0, 3], box[i1, 3]), box[i2, 3])
            if xs <= xe and ys <= ye:
                _triangle(U[i0], V[i0], W[i0], U[i1], V[i1], W[i1], U[i2], V[i2], W[i2],
                          np.int64(xs), np.int64(xe), np.int64(ys), np.int64(ye), x0, y0,
                          far_test, far, obj, zbuf, ibuf, hits)
        elif zmn < near and max(max(Z[i0], Z[i1]), Z[i2]) >= near:
            # Cut to the polygon at z >= near: vertex i, then the crossing of edge
            # (i, i + 1), computed from the lower vertex index (bit-identical in both
            # faces of the edge); fanned from its first vertex.
            cnt = 0
            for e in range(3):
                a = i0 if e == 0 else (i1 if e == 1 else i2)
                b = i1 if e == 0 else (i2 if e == 1 else i0)
                if Z[a] >= near:
                    pu[cnt], pv[cnt], pw[cnt] = U[a], V[a], W[a]
                    for j in range(4):
                        pc[cnt, j] = box[a, j]
                    cnt += 1
                if (Z[a] - near) * (Z[b] - near) < 0:
                    lo, hi = min(a, b), max(a, b)
                    # camera x, y of both ends, as in _vertices
                    xl = (R[0, 0] * vt[0, lo] + R[0, 1] * vt[1, lo] + R[0, 2] * vt[2, lo]) + t[0]
                    yl = (R[1, 0] * vt[0, lo] + R[1, 1] * vt[1, lo] + R[1, 2] * vt[2, lo]) + t[1]
                    xh = (R[0, 0] * vt[0, hi] + R[0, 1] * vt[1, hi] + R[0, 2] * vt[2, hi]) + t[0]
                    yh = (R[1, 0] * vt[0, hi] + R[1, 1] * vt[1, hi] + R[1, 2] * vt[2, hi]) + t[1]
                    lam = (near - Z[lo]) / (Z[hi] - Z[lo])
                    xn, yn = xl + lam * (xh - xl), yl + lam * (yh - yl)
                    w = 1.0 / near
                    pu[cnt], pv[cnt], pw[cnt] = (fx * xn + s * yn) * w + cx, fy * yn * w + cy, w
                    c = _box_codes(pu[cnt], pv[cnt], float(x0), float(y0), float(x1), float(y1))
                    for j in range(4):
                        pc[cnt, j] = _field(c, j)
                    cnt += 1
            for q in range(1, cnt - 1):  # triangles (0, 1, 2) and (0, 2, 3)
                r = q + 1
                xs = min(min(pc[0, 0], pc[q, 0]), pc[r, 0])
                xe = max(max(pc[0, 1], pc[q, 1]), pc[r, 1])
                ys = min(min(pc[0, 2], pc[q, 2]), pc[r, 2])
                ye = max(max(pc[0, 3], pc[q, 3]), pc[r, 3])
                if xs <= xe and ys <= ye:
                    _triangle(pu[0], pv[0], pw[0], pu[q], pv[q], pw[q], pu[r], pv[r], pw[r],
                              xs, xe, ys, ye, x0, y0, far_test, far, obj, zbuf, ibuf, hits)


@njit(**_JIT)
def _raster(vt, faces, R, t, K, rect, near, far, cull, cam, thr, obj, zbuf, ibuf, hits,
            F, code, box, sel) -> tuple[bool, float, float]:
    """Rasterize one mesh (vt (3, n) mm, faces (m, 3)) at pose R, t into the buffers of
    ``rect`` = (x0, y0, x1, y1): zbuf (h, w) float64 (min), ibuf (h, w) int32 (``obj`` at
    the nearest surface, the lowest obj on ties; (0, 0) to skip), hits (h, w) int32
    (fragments per pixel, for tests; (0, 0) to skip). cull (m, 5), cam (the camera centre
    in model coordinates) and thr: back-face culling ((0, 5): none). Scratch, reused
    across calls (fresh arrays of this size cost page faults, more than the rest here):
    F (4, >= n) float64, code (>= n,) int64 and box, the same memory as (>= n, 4) int16,
    sel (>= m,) int32.

    Returns (done, min z, max z). Not done: the mesh reaches z < near or z > far, and the
    caller finishes with :func:`_clipped` on the same scratch (a separate dispatch, so
    that its compilation waits for the first render that needs it)."""
    n = vt.shape[1]
    _vertices(vt, R, t, K, rect, F, code)
    zlo, zhi = _range(F[3], n)
    if zlo < near or zhi > far:
        return False, zlo, zhi
    cnt = _select(faces, box, cull, cam, thr, sel)  # (every z >= near: culling is exact)
    x0, y0 = rect[0], rect[1]
    U, V, W = F[0], F[1], F[2]
    for q in range(cnt):
        k = sel[q]
        i0, i1, i2 = faces[k, 0], faces[k, 1], faces[k, 2]
        xs = min(min(box[i0, 0], box[i1, 0]), box[i2, 0])
        xe = max(max(box[i0, 1], box[i1, 1]), box[i2, 1])
        ys = min(min(box[i0, 2], box[i1, 2]), box[i2, 2])
        ye = max(max(box[i0, 3], box[i1, 3]), box[i2, 3])
        _triangle(U[i0], V[i0], W[i0], U[i1], V[i1], W[i1], U[i2], V[i2], W[i2],
                  np.int64(xs), np.int64(xe), np.int64(ys), np.int64(ye), x0, y0,
                  False, far, obj, zbuf, ibuf, hits)
    return True, zlo, zhi


@njit(**_JIT)
def _depth(zbuf: np.ndarray) -> np.ndarray:
    """The float32 depth image of a z-buffer: z rounded to float32, 0 where inf."""
    out = np.empty(zbuf.shape, np.float32)
    for i in range(zbuf.shape[0]):
        for j in range(zbuf.shape[1]):
            z = zbuf[i, j]
            out[i, j] = 0 if z == np.inf else np.float32(z)
    return out


_NONE_I = np.zeros((0, 0), np.int32)  # "no buffer" for ibuf / hits
_NONE_C = np.zeros((0, 5))  # "no culling"


class CpuRenderer(RendererBase):
    """Exact depth / instance rasterizer on the CPU (numba), API and pixels of the OpenGL
    ``benchmarks.gl_render.Renderer``.

    Renders write no shared state (meshes are read only; kernel scratch is per thread)
    and release the GIL, so one renderer may serve several threads in parallel; close()
    only drops the meshes. The kernels are compiled on first use and cached on disk
    (numba ``cache=True``), then loaded by later processes (times in
    ``benchmarks/README.md``).

    Args:
        width: image width, px (at most 32000).
        height: image height, px (at most 32000).
        clip_near: near clipping distance along z, mm.
        clip_far: far clipping distance along z, mm.

    Raises:
        ValueError: an image size beyond 32000 px.
    """

    def __init__(self, width: int, height: int, clip_near: float = 10.0, clip_far: float = 10000.0):
        super().__init__(width, height, clip_near, clip_far)
        if max(self.width, self.height) > 32000:
            raise ValueError(f"image size {self.width}x{self.height} exceeds 32000")
        self._local = threading.local()  # per-thread kernel scratch, see _scratch

    def _scratch(self, n: int, m: int) -> tuple[np.ndarray, ...]:
        """This thread's kernel scratch for ``n`` vertices and ``m`` faces (grown on
        demand): F (4, n) float64, code (n,) int64, box (its (n, 4) int16 view), sel."""
        buf = getattr(self._local, "buf", None)
        if buf is None or buf[1].shape[0] < n or buf[3].shape[0] < m:
            if buf is not None:
                n, m = max(n, buf[1].shape[0]), max(m, buf[3].shape[0])
            code = np.empty(n, np.int64)
            buf = self._local.buf = (np.empty((4, n)), code, code.view(np.int16).reshape(n, 4),
                                     np.empty(m, np.int32))
        return buf

    def add_model(self, obj_id: int, vertices: np.ndarray, faces: np.ndarray) -> None:
        """Store a triangle mesh under ``obj_id`` (replaces an existing one).

        A mesh that is watertight and orientable (identical vertex positions merged) gets
        back-face culling data, re-wound first if its winding is not consistent.

        Args:
            obj_id: the model's id.
            vertices: (n, 3) model coordinates, mm.
            faces: (m, 3) vertex indices.

        Raises:
            ValueError: a malformed mesh (see :func:`check_mesh`).
        """
        v, f = check_mesh(vertices, faces)
        if len(v) >= 2**31:
            raise ValueError(f"at most 2**31 - 1 vertices, got {len(v)}")
        f = np.ascontiguousarray(f, dtype=np.int32)
        mesh = _CpuMesh(np.ascontiguousarray(v.T), f, *mesh_bounds(v))
        sign = _orientation(v, f)
        if sign is not None and sign.any():
            p0, p1, p2 = (v[f[:, i]] for i in range(3))
            n = np.cross(p1 - p0, p2 - p0) * sign[:, None]
            offsets = np.einsum("ij,ij->i", n, p0)
            mesh.cull = np.column_stack([n, offsets, 1e-9 * np.linalg.norm(n, axis=1)])
            mesh.radius = float(np.linalg.norm(v, axis=1).max())
        self._meshes[obj_id] = mesh

    def _draw(self, items: list, K: np.ndarray, rect: Rect, want_inst: bool, hits=None):
        """Z-buffer ``items`` inside ``rect``: (depth, inst or None) crops. ``hits``, an
        (h, w) int32 array, gets the number of fragments (covering triangles) per pixel."""
        x0, y0, x1, y1 = rect
        zbuf = np.full((y1 - y0, x1 - x0), np.inf)
        ibuf = np.full(zbuf.shape, -1, np.int32) if want_inst else _NONE_I
        box = np.array(rect, np.int64)
        K = np.ascontiguousarray(K)
        for i, (m, R, t) in enumerate(items):
            if m is None:
                continue
            cull, cam, thr = _NONE_C, t, 0.0
            if m.cull is not None:
                # Cull clear back faces: the camera centre c (model frame) on the inner side
                # of the face plane, n . (c - V0) < 0. Exact for a closed mesh seen from
                # outside with nothing near-clipped (the kernel checks that every vertex is
                # at z >= clip_near; sidedness survives any affine x -> Rx + t).
                try:
                    cam = np.linalg.solve(R, -t)
                except np.linalg.LinAlgError:
                    pass
                else:
                    cull, thr = m.cull, m.radius + float(np.linalg.norm(cam))
            R, t, cam = np.ascontiguousarray(R), np.ascontiguousarray(t), np.ascontiguousarray(cam)
            near, far, hits_ = self.clip_near, self.clip_far, _NONE_I if hits is None else hits
            F, code, codes, sel = self._scratch(m.vt.shape[1], len(m.faces))
            done, zlo, zhi = _raster(m.vt, m.faces, R, t, K, box, near, far, cull, cam, thr, i,
                                     zbuf, ibuf, hits_, F, code, codes, sel)
            if not done:  # near / far clipping; culling only with every vertex at z >= near
                _clipped(m.vt, m.faces, R, t, K, box, near, far, cull, cam, thr, i, zbuf, ibuf,
                         hits_, F, codes, len(cull) > 0 and zlo >= near, zhi > far)
        return _depth(zbuf), (ibuf if want_inst else None)
