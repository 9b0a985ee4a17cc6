"""Labels of a rendered image by rasterization (:class:`evaluation.raster.CpuRenderer`,
the numba CPU rasterizer; no OpenGL): exact z-depth of the whole scene, instance ids
from ONE render of all surfaces (so visible masks never overlap), full silhouettes, BOP
gt_info, COCO RLE and the x/y/z rotation-axis primitive images of PrimA6D (geometry of
:mod:`evaluation.geometry.primitive` and ``docs/datagen.md``, "What a split contains":
flat colours on black, unoccluded).

Rasterizer model ids: objects use their obj_id; scene surfaces (distractors, floor,
walls) SURFACE_ID + k; primitive boxes PRIMITIVE_ID + 4 obj_id + part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evaluation import bop
from evaluation.geometry import primitive as P
from evaluation.raster import CpuRenderer as Renderer

SURFACE_ID = 10_000_000
PRIMITIVE_ID = 20_000_000


@dataclass
class ImageLabels:
    """Labels of one image; per-instance lists follow the scene's instance order."""

    depth: np.ndarray  # (H, W) float32 z mm of the nearest surface, 0 where nothing
    masks: list[np.ndarray]  # (H, W) bool full silhouettes
    masks_visib: list[np.ndarray]  # (H, W) bool visible parts, pairwise disjoint
    gt_info: list[bop.GtInfo]
    primitives: list[np.ndarray]  # (3, H, W, 3) uint8 per instance, or empty


def box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed axis-aligned box mesh.

    Args:
        lo: (3,) min corner, mm.
        hi: (3,) max corner, mm.

    Returns:
        (8, 3) vertices and (12, 3) faces, wound outward.
    """
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def bbox(mask: np.ndarray, offset: tuple[int, int] = (0, 0)) -> tuple[int, int, int, int]:
    """Bounding box of the set pixels (bop_toolkit calc_2d_bbox).

    Args:
        mask: (H, W) bool mask.
        offset: (x0, y0) px added to the box (for a crop of a larger image).

    Returns:
        (x, y, w, h) px, or (-1, -1, -1, -1) when no pixel is set.
    """
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return (-1, -1, -1, -1)
    x0, y0 = int(xs.min()) + offset[0], int(ys.min()) + offset[1]
    return (x0, y0, int(xs.max()) + offset[0] - x0, int(ys.max()) + offset[1] - y0)


def rle(mask: np.ndarray) -> dict:
    """Uncompressed COCO RLE of a mask: column-major run lengths starting with zeros."""
    flat = np.asarray(mask, bool).ravel(order="F")
    change = np.flatnonzero(np.diff(flat.astype(np.int8))) + 1
    edges = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(edges).tolist()
    if flat.size and flat[0]:
        counts = [0] + counts
    return {"counts": counts, "size": [int(mask.shape[0]), int(mask.shape[1])]}


class Labeler:
    """Computes ImageLabels; holds the rasterizers (one of the image size, one of 3x the
    size for silhouettes truncated by the image border) for a worker's lifetime."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = width, height
        self.ren = Renderer(width, height)
        self._big: Renderer | None = None
        self._models: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def add_model(self, obj_id: int, vertices: np.ndarray, faces: np.ndarray, diameter: float) -> None:
        """Upload an object model and its primitive boxes (once per worker)."""
        if self.ren.has_model(obj_id):
            return
        self.ren.add_model(obj_id, vertices, faces)
        self._models[obj_id] = (vertices, faces)
        self.add_primitive(obj_id, diameter)

    def add_primitive(self, obj_id: int, diameter: float) -> None:
        """Upload the four primitive boxes of an object of ``diameter`` mm (once)."""
        if self.ren.has_model(PRIMITIVE_ID + 4 * obj_id):
            return
        for part, (lo, hi) in enumerate(P.boxes(diameter)):
            self.ren.add_model(PRIMITIVE_ID + 4 * obj_id + part, *box_mesh(lo, hi))

    def set_surfaces(self, meshes: list[tuple[np.ndarray, np.ndarray]]) -> int:
        """Upload the scene's unannotated surfaces (world coordinates); returns their count."""
        for k, (v, f) in enumerate(meshes):
            self.ren.add_model(SURFACE_ID + k, v, f)
        return len(meshes)

    def full_silhouette(self, obj_id: int, R: np.ndarray, t: np.ndarray, K: np.ndarray,
                        roi: tuple[np.ndarray, tuple[int, int]] | None = None
                        ) -> tuple[np.ndarray, int, tuple[int, int, int, int]]:
        """The silhouette of one object, also where it leaves the image.

        Args:
            obj_id: an added model.
            R: (3, 3) model-to-camera rotation.
            t: (3,) model-to-camera translation, mm.
            K: (3, 3) intrinsic matrix, px.
            roi: this pose's ``render_depth_roi`` if the caller has it already.

        Returns:
            The (H, W) bool in-image mask, the pixel count of the whole silhouette (also
            outside the image) and its bbox (x, y, w, h) in image coordinates (BOP:
            bbox_obj may extend past the border).
        """
        crop, (x0, y0) = self.ren.render_depth_roi(obj_id, R, t, K) if roi is None else roi
        mask = np.zeros((self.height, self.width), bool)
        mask[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]] = crop > 0
        h, w = crop.shape  # the crop is the rectangle the object can cover, clipped to the image
        inside = crop.size == 0 or (x0 > 0 and y0 > 0 and x0 + w < self.width and y0 + h < self.height)
        if inside:
            return mask, int(mask.sum()), bbox(mask)
        if self._big is None:
            self._big = Renderer(3 * self.width, 3 * self.height)
        if not self._big.has_model(obj_id):
            self._big.add_model(obj_id, *self._models[obj_id])
        Kb = K.copy()
        Kb[0, 2] += self.width
        Kb[1, 2] += self.height
        big = self._big.render_depth(obj_id, R, t, Kb) > 0
        return mask, int(big.sum()), bbox(big, (-self.width, -self.height))

    def label(self, objects: list[tuple[int, np.ndarray, np.ndarray]], n_surfaces: int,
              R_w2c: np.ndarray, t_w2c: np.ndarray, K: np.ndarray, primitives: bool = True) -> ImageLabels:
        """Labels of one view.

        Args:
            objects: (obj_id, R_m2c (3, 3), t_m2c (3,) mm) in instance order.
            n_surfaces: the number of surfaces of :meth:`set_surfaces`.
            R_w2c: (3, 3) world-to-camera rotation (the surfaces are in world
                coordinates).
            t_w2c: (3,) world-to-camera translation, mm.
            K: (3, 3) intrinsic matrix, px.
            primitives: also render the primitive images.

        Returns:
            The image's labels.
        """
        scene = list(objects) + [(SURFACE_ID + k, R_w2c, t_w2c) for k in range(n_surfaces)]
        depth, inst = self.ren.render_instances(scene, K)
        masks, visib, infos, prims = [], [], [], []
        for i, (obj_id, R, t) in enumerate(objects):
            full, n_all, bb_obj = self.full_silhouette(obj_id, R, t, K)
            mv = inst == i
            n_vis = int(mv.sum())
            masks.append(full)
            visib.append(mv)
            infos.append(bop.GtInfo(
                bbox_obj=bb_obj if n_vis > 0 else (-1, -1, -1, -1), bbox_visib=bbox(mv),
                px_count_all=n_all, px_count_valid=int((full & (depth > 0)).sum()), px_count_visib=n_vis,
                visib_fract=n_vis / n_all if n_all > 0 else 0.0))
            if primitives:
                prims.append(self.primitive_images(obj_id, R, t, K))
        return ImageLabels(depth=depth, masks=masks, masks_visib=visib, gt_info=infos, primitives=prims)

    def primitive_images(self, obj_id: int, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
        """The three primitive images of one object.

        Args:
            obj_id: an object with primitive boxes (:meth:`add_primitive`).
            R: (3, 3) model-to-camera rotation.
            t: (3,) model-to-camera translation, mm.
            K: (3, 3) intrinsic matrix, px.

        Returns:
            (3, H, W, 3) uint8: for axis a, the cube (white) and the a-bar (red, green,
            blue) at the object's pose, unoccluded by anything else, black elsewhere.
        """
        out = np.zeros((3, self.height, self.width, 3), np.uint8)
        base = PRIMITIVE_ID + 4 * obj_id
        for a in range(3):
            _, inst = self.ren.render_instances([(base, R, t), (base + 1 + a, R, t)], K)
            out[a][inst == 0] = P.CUBE_COLOR
            out[a][inst == 1] = P.COLORS[a]
        return out

    def close(self) -> None:
        self.ren.close()
        if self._big is not None:
            self._big.close()
