"""``datagen gtinfo``: masks and ``scene_gt_info.json`` of an existing BOP split (real
LM-O test images, say) from its scene_gt.json and scene_camera.json, as bop_toolkit's
scripts calc_gt_masks.py and calc_gt_info.py compute them.

Each GT instance is rendered alone at its GT pose with its image's cam_K (CPU
rasterizer, through :class:`datagen.labels.Labeler`):

- ``mask/IMID_GTID.png``: the silhouette inside the image (rendered depth > 0).
- ``mask_visib/IMID_GTID.png``: with ``depth/IMID.png``, BOP19 visibility with
  bop_toolkit's pixel conventions: the rendered and the real depth (PNG value x
  depth_scale, mm) become distances from the camera centre
  (:func:`evaluation.errors.depth_to_distance`), and a silhouette pixel is visible where
  ``dist_gt - dist_real <= delta`` (float32, as bop_toolkit) or the real depth is
  missing (0). Without a depth image: a z-buffer among the image's GT instances, a
  pixel is visible where this instance's rendered depth is the nearest of all (equal
  nearest depths: visible in each).
- ``scene_gt_info.json`` (:class:`evaluation.bop.GtInfo`, the writer ``datagen render``
  uses): ``bbox_obj`` of the whole silhouette, its part beyond the image border
  included (rendered at 3x the image size, as bop_toolkit; -1s when nothing is
  visible, as calc_gt_info), ``bbox_visib``, ``px_count_all`` (whole silhouette),
  ``px_count_valid`` (silhouette pixels in the image with real depth > 0; without a
  depth image every pixel counts as valid: the silhouette pixels in the image, so
  valid <= all as in every BOP dataset), ``px_count_visib`` and
  ``visib_fract`` = visib / all (0 when all is 0). Boxes are (x, y, w, h) with
  w = x_max - x_min as bop_toolkit's calc_2d_bbox, (-1, -1, -1, -1) when empty.

Every file is written atomically; ``scene_gt_info.json`` last, so a scene counts as
complete (and is skipped unless ``overwrite``) when it exists, matches scene_gt.json
entry for entry and every mask exists. Bad input raises :class:`evaluation.bop.FormatError`
naming the file and the field; scene_gt.json, scene_camera.json and the object ids and
models of every scene are checked before anything is written.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evaluation import bop
from evaluation.errors import depth_to_distance
from prima6d_common.tmpfiles import clean_stale

from .labels import Labeler, bbox

#: bop_toolkit's default visibility tolerance (mm).
DELTA_MM = 15.0
MASK_KINDS = ("mask", "mask_visib")


@dataclass(frozen=True)
class InstanceLabels:
    """Masks (H, W) bool and GtInfo of one GT instance."""

    mask: np.ndarray
    mask_visib: np.ndarray
    info: bop.GtInfo


@dataclass(frozen=True)
class GtInfoSummary:
    """What :func:`write_gt_info` did."""

    scenes_written: int
    scenes_skipped: int
    images: int  # images written
    instances: int  # GT instances written


def image_labels(lab: Labeler, objects: Sequence[tuple[int, np.ndarray, np.ndarray]], K: np.ndarray,
                 depth: np.ndarray | None = None, delta: float = DELTA_MM) -> list[InstanceLabels]:
    """Masks and GtInfo of the GT instances of one image.

    Args:
        lab: a Labeler of the image size holding the objects' models (``add_model``).
        objects: (obj_id, R_m2c (3, 3), t_m2c (3,) mm) in scene_gt order.
        K: (3, 3) intrinsic matrix, px.
        depth: (H, W) real depth, mm (0 = missing), or None for the z-buffer visibility.
        delta: visibility tolerance, mm.

    Returns:
        One InstanceLabels per object, in order.

    Raises:
        ValueError: ``depth`` not of the image size.
    """
    H, W = lab.height, lab.width
    if depth is not None and depth.shape != (H, W):
        raise ValueError(f"depth is {depth.shape[1]}x{depth.shape[0]}, the image {W}x{H}")
    K = np.asarray(K, np.float64)
    sil, crops = [], []
    for obj_id, R, t in objects:
        crops.append(lab.ren.render_depth_roi(obj_id, R, t, K))
        sil.append(lab.full_silhouette(obj_id, R, t, K, crops[-1]))  # + the 3x render of truncated ones
    nearest = None
    if depth is None:
        nearest = np.full((H, W), np.inf, np.float32)
        for crop, (x0, y0) in crops:
            win = nearest[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]]
            np.minimum(win, np.where(crop > 0, crop, np.float32(np.inf)), out=win)
    out = []
    for (full, n_all, bb_obj), (crop, (x0, y0)) in zip(sil, crops, strict=True):
        h, w = crop.shape
        vis = np.zeros((H, W), bool)
        if crop.size:
            if nearest is None:
                real = depth_to_distance(depth[y0:y0 + h, x0:x0 + w], K, (x0, y0))  # type: ignore[index]
                ren = depth_to_distance(crop, K, (x0, y0))
                v = ((ren.astype(np.float32) - real.astype(np.float32) <= delta) | (real == 0)) & (ren > 0)
            else:
                v = (crop > 0) & (crop <= nearest[y0:y0 + h, x0:x0 + w])
            vis[y0:y0 + h, x0:x0 + w] = v
        n_vis = int(vis.sum())
        n_valid = int((full if depth is None else full & (depth > 0)).sum())
        out.append(InstanceLabels(full, vis, bop.GtInfo(
            bbox_obj=bb_obj if n_vis > 0 else (-1, -1, -1, -1), bbox_visib=bbox(vis), px_count_all=n_all,
            px_count_valid=n_valid, px_count_visib=n_vis, visib_fract=n_vis / n_all if n_all > 0 else 0.0)))
    return out


def _complete(sdir: Path, gt: dict[int, list[bop.GtPose]]) -> bool:
    """scene_gt_info.json matches scene_gt.json entry for entry and every mask exists."""
    path = sdir / "scene_gt_info.json"
    if not path.is_file():
        return False
    try:
        info = bop.read_scene_gt_info(path)
    except bop.FormatError:
        return False
    if {k: len(v) for k, v in info.items()} != {k: len(v) for k, v in gt.items()}:
        return False
    return all(bop.image_path(sdir, kind, im_id, gt_id).is_file()
               for im_id, poses in gt.items() for gt_id in range(len(poses)) for kind in MASK_KINDS)


def _check(sdir: Path, gt: dict[int, list[bop.GtPose]], cams: dict[int, bop.CameraInfo],
           infos: dict[int, bop.ModelInfo], mdir: Path) -> None:
    for im_id, poses in sorted(gt.items()):
        if im_id not in cams:
            raise bop.FormatError(sdir / "scene_camera.json", str(im_id), "image of scene_gt.json has no camera")
        if cams[im_id].depth_scale is None and bop.image_path(sdir, "depth", im_id).is_file():
            raise bop.FormatError(sdir / "scene_camera.json", f"{im_id}.depth_scale",
                                  f"missing (needed to read depth/{im_id:06d}.png)")
        for gt_id, g in enumerate(poses):
            field = f"{im_id}[{gt_id}].obj_id"
            if g.obj_id not in infos:
                raise bop.FormatError(sdir / "scene_gt.json", field,
                                      f"unknown object id {g.obj_id} (models: {sorted(infos)})")
            if not bop.model_path(mdir, g.obj_id).is_file():
                raise bop.FormatError(sdir / "scene_gt.json", field,
                                      f"model of object {g.obj_id} not found: {bop.model_path(mdir, g.obj_id)}")


def write_gt_info(dataset: str | Path, split: str, delta: float = DELTA_MM, overwrite: bool = False,
                  progress: Callable[[int, int], None] | None = None) -> GtInfoSummary:
    """Write mask/, mask_visib/ and scene_gt_info.json for every scene of a split.

    Args:
        dataset: dataset folder.
        split: the split.
        delta: visibility tolerance, mm.
        overwrite: redo scenes already complete (else they are skipped).
        progress: progress(done, total), called in images (skipped ones count as done).

    Returns:
        What was done.

    Raises:
        FormatError: (file and field) bad input: scene files, object ids and models are
            checked before anything is written.
        DatasetNotFoundError: the dataset, split or models folder is missing.
    """
    if not delta >= 0:
        raise ValueError(f"delta must be >= 0 mm, got {delta}")
    dataset = Path(dataset)
    scenes = bop.list_scenes(dataset, split)
    clean_stale(dataset / split, recursive=True)  # temporaries of a killed earlier run
    mdir = bop.models_dir(dataset)
    infos = bop.read_models_info(mdir / "models_info.json")
    todo, n_total, skipped = [], 0, 0
    for s in scenes:  # check everything first
        sdir = bop.scene_dir(dataset, split, s)
        gt = bop.read_scene_gt(sdir / "scene_gt.json")
        cams = bop.read_scene_camera(sdir / "scene_camera.json")
        _check(sdir, gt, cams, infos, mdir)
        n_total += len(gt)
        if not overwrite and _complete(sdir, gt):
            skipped += 1
            continue
        todo.append((s, sdir, gt, cams))
    done = n_total - sum(len(gt) for _, _, gt, _ in todo)
    if progress:
        progress(done, n_total)

    meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    labelers: dict[tuple[int, int], Labeler] = {}

    def labeler(size: tuple[int, int], obj_ids: list[int]) -> Labeler:
        if size not in labelers:
            labelers[size] = Labeler(*size)
        lab = labelers[size]
        for i in obj_ids:
            if i not in meshes:
                m = bop.load_model(bop.model_path(mdir, i))
                meshes[i] = (np.asarray(m.vertices, np.float64), np.asarray(m.faces))
            lab.add_model(i, *meshes[i], infos[i].diameter)
        return lab

    n_inst = n_images = 0
    try:
        for s, sdir, gt, cams in todo:
            out: dict[int, list[bop.GtInfo]] = {}
            for im_id, poses in sorted(gt.items()):
                size = bop.image_size(dataset, split, s, im_id)
                lab = labeler(size, [g.obj_id for g in poses])
                depth = None
                dpath = bop.image_path(sdir, "depth", im_id)
                if dpath.is_file():
                    depth = bop.read_depth(dpath, cams[im_id].depth_scale)  # type: ignore[arg-type]
                    if depth.shape != (size[1], size[0]):
                        raise bop.FormatError(dpath, None, f"depth image is {depth.shape[1]}x{depth.shape[0]}, "
                                              f"the images {size[0]}x{size[1]}")
                labels = image_labels(lab, [(g.obj_id, g.R, g.t) for g in poses], cams[im_id].K, depth, delta)
                for gt_id, lb in enumerate(labels):
                    bop.write_mask(bop.image_path(sdir, "mask", im_id, gt_id), lb.mask)
                    bop.write_mask(bop.image_path(sdir, "mask_visib", im_id, gt_id), lb.mask_visib)
                out[im_id] = [lb.info for lb in labels]
                n_inst += len(labels)
                n_images += 1
                done += 1
                if progress:
                    progress(done, n_total)
            bop.write_scene_gt_info(sdir / "scene_gt_info.json", out)
    finally:
        for lab in labelers.values():
            lab.close()
    return GtInfoSummary(scenes_written=len(todo), scenes_skipped=skipped, images=n_images, instances=n_inst)
