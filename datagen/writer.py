"""BOP writer: one scene folder, written under a temporary name and renamed when complete.

Layout (bop_toolkit docs/bop_datasets_format.md plus this project's additions):
SPLIT/SCENEID/{scene_camera, scene_gt, scene_gt_info, scene_gt_coco}.json, rgb/, depth/,
depth_exr/, depth_noisy/, mask/, mask_visib/, primitive_x|y|z/.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from evaluation import bop

from .labels import ImageLabels, bbox, rle

#: ``info.version`` of scene_gt_coco.json: "1" had visible boxes (w = x_max - x_min) and ids from 0;
#: "2" has bop_toolkit's amodal COCO boxes (the full in-image silhouette, w = x_max - x_min + 1).
DATAGEN_COCO_VERSION = "2"


def scene_tmp_dir(split_dir: Path, scene_id: int) -> Path:
    """The temporary folder of an unfinished scene (removed and redone on resume)."""
    return split_dir / f".{scene_id:06d}.tmp"


class SceneWriter:
    """Accumulates the images of a scene; ``finish`` writes the JSON files and renames."""

    def __init__(self, split_dir: Path, scene_id: int, depth_scale: float, rgb_ext: str, categories: dict[int, str]):
        self.final = split_dir / f"{scene_id:06d}"
        self.dir = scene_tmp_dir(split_dir, scene_id)
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir.mkdir(parents=True)
        self.depth_scale, self.rgb_ext, self.categories = depth_scale, rgb_ext, categories
        self.gt: dict[int, list[bop.GtPose]] = {}
        self.cams: dict[int, bop.CameraInfo] = {}
        self.info: dict[int, list[bop.GtInfo]] = {}
        self.coco_images: list[dict] = []
        self.coco_anns: list[dict] = []

    def add(self, im_id: int, rgb: np.ndarray, labels: ImageLabels, poses: list[bop.GtPose], K: np.ndarray,
            R_w2c: np.ndarray, t_w2c: np.ndarray, depth_exr: bool, noisy: np.ndarray | None = None) -> None:
        """Write the images of one view and remember its annotations.

        Args:
            im_id: image id.
            rgb: (H, W, 3) uint8 RGB image.
            labels: the view's depth, masks, GT info and primitives, per instance in the
                order of ``poses``.
            poses: the instances' GT poses (scene_gt order).
            K: (3, 3) intrinsic matrix, px.
            R_w2c: (3, 3) world-to-camera rotation.
            t_w2c: (3,) world-to-camera translation, mm.
            depth_exr: also write the depth as OpenEXR (``depth_exr/``).
            noisy: optional (H, W) noisy depth, mm, written to ``depth_noisy/``.
        """
        d = self.dir
        bop.write_rgb(d / "rgb" / f"{im_id:06d}.{self.rgb_ext}", rgb)
        bop.write_depth(bop.image_path(d, "depth", im_id), labels.depth, self.depth_scale)
        if depth_exr:
            bop.write_depth_exr(bop.image_path(d, "depth_exr", im_id), labels.depth)
        if noisy is not None:
            bop.write_depth(d / "depth_noisy" / f"{im_id:06d}.png", noisy, self.depth_scale)
        for gt_id in range(len(poses)):
            bop.write_mask(bop.image_path(d, "mask", im_id, gt_id), labels.masks[gt_id])
            bop.write_mask(bop.image_path(d, "mask_visib", im_id, gt_id), labels.masks_visib[gt_id])
            for a, axis in enumerate("xyz"):
                if labels.primitives:
                    bop.write_primitive(bop.image_path(d, f"primitive_{axis}", im_id, gt_id), labels.primitives[gt_id][a])
            gi = labels.gt_info[gt_id]
            if gi.px_count_visib > 0:  # bop_toolkit calc_gt_coco.py (bbox_type amodal), ids from 1 as COCO needs
                x, y, bw, bh = bbox(labels.masks[gt_id])  # the full silhouette inside the image
                self.coco_anns.append({
                    "id": len(self.coco_anns) + 1, "image_id": im_id, "category_id": poses[gt_id].obj_id,
                    "iscrowd": 0, "area": gi.px_count_visib, "bbox": [x, y, bw + 1, bh + 1],
                    "segmentation": rle(labels.masks_visib[gt_id]),
                    "width": rgb.shape[1], "height": rgb.shape[0], "ignore": gi.visib_fract < 0.1})
        h, w = rgb.shape[:2]
        self.coco_images.append({"id": im_id, "file_name": f"rgb/{im_id:06d}.{self.rgb_ext}", "width": w, "height": h})
        self.gt[im_id] = poses
        self.info[im_id] = labels.gt_info
        self.cams[im_id] = bop.CameraInfo(K=K, depth_scale=self.depth_scale, R_w2c=R_w2c, t_w2c=t_w2c)

    def finish(self) -> Path:
        """Write the scene JSON files and move the folder to its final name (replacing an
        existing scene folder).

        Returns:
            The final scene folder.
        """
        bop.write_scene_gt(self.dir / "scene_gt.json", self.gt)
        bop.write_scene_camera(self.dir / "scene_camera.json", self.cams)
        bop.write_scene_gt_info(self.dir / "scene_gt_info.json", self.info)
        bop.write_json(self.dir / "scene_gt_coco.json", {
            "info": {"description": "prima6d datagen", "version": DATAGEN_COCO_VERSION},
            "categories": [{"id": i, "name": n, "supercategory": "object"} for i, n in sorted(self.categories.items())],
            "images": self.coco_images, "annotations": self.coco_anns})
        if self.final.exists():
            shutil.rmtree(self.final)
        os.replace(self.dir, self.final)
        return self.final
