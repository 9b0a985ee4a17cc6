"""Training data from BOP datasets: object crops with primitive and keypoint targets,
and full images with class maps for the segmentation network.

Reads datasets written by ``datagen render`` (or real ones after ``datagen primitives``).
A crop is taken around an instance's visible box (``scene_gt_info.json``) with jitter,
resampled to ``crop_size`` (64 px); the targets are the x/y/z primitive images cropped
the same way and the 3 x 14 primitive keypoints projected with the GT pose and mapped
into the crop (:mod:`model.crop` conventions). Augmentation (``datagen.augment``) acts
on the RGB crop only, so every target stays valid.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from datagen.augment import Augmenter
from datagen.augment import build as build_augmenter
from datagen.augment import load_config as load_augment_config
from evaluation.bop import (
    FormatError,
    image_path,
    list_scenes,
    models_dir,
    read_mask,
    read_models_info,
    read_primitive,
    read_rgb,
    read_scene_camera,
    read_scene_gt,
    read_scene_gt_info,
    scene_dir,
    split_dir,
)
from evaluation.errors import project, transform
from evaluation.geometry.primitive import keypoints_3d
from evaluation.geometry.symmetry import canonical_rotations, symmetry_transforms

from .config import DataConfig
from .crop import crop_box, crop_image, to_crop

AXES = "xyz"


class MissingPrimitivesError(FileNotFoundError):
    """A dataset without primitive_x|y|z images; the message names the command to make them."""


@dataclass(frozen=True)
class Instance:
    """One annotated instance: where it is and its GT (R (3, 3), t (3,) mm, K (3, 3) px)."""

    scene: Path
    scene_id: int
    im_id: int
    gt_id: int
    obj_id: int
    bbox_visib: tuple[int, int, int, int]
    visib_fract: float
    R: np.ndarray
    t: np.ndarray
    K: np.ndarray


def object_diameters(dataset: str | Path) -> dict[int, float]:
    """{obj_id: diameter mm} from the dataset's models_info.json."""
    info = read_models_info(models_dir(dataset) / "models_info.json")
    return {k: v.diameter for k, v in info.items()}


def index_instances(dataset: str | Path, split: str, obj_ids: list[int] | None = None,
                    min_visib_fract: float = 0.0, min_px: int = 1) -> list[Instance]:
    """The GT instances of a split that are visible enough.

    Args:
        dataset: dataset folder.
        split: the split.
        obj_ids: the objects; None for all.
        min_visib_fract: the least visible fraction.
        min_px: the least number of visible pixels.

    Returns:
        The instances, in scene / image / gt order.
    """
    out: list[Instance] = []
    split_dir(dataset, split)  # clear error for a missing split
    for sid in list_scenes(dataset, split):
        sdir = scene_dir(dataset, split, sid)
        gt_info_path = sdir / "scene_gt_info.json"
        if not gt_info_path.is_file():
            raise FormatError(gt_info_path, None, "missing (datagen writes it; for other datasets run "
                              "bop_toolkit's calc_gt_info)")
        cams = read_scene_camera(sdir / "scene_camera.json")
        gts = read_scene_gt(sdir / "scene_gt.json")
        infos = read_scene_gt_info(gt_info_path)
        for im_id, gt_list in sorted(gts.items()):
            if im_id not in cams:
                raise FormatError(sdir / "scene_camera.json", str(im_id), "image of scene_gt.json missing")
            for gt_id, gt in enumerate(gt_list):
                if obj_ids is not None and gt.obj_id not in obj_ids:
                    continue
                try:
                    inf = infos[im_id][gt_id]
                except (KeyError, IndexError):
                    raise FormatError(gt_info_path, f"{im_id}[{gt_id}]", "entry missing") from None
                if inf.visib_fract < min_visib_fract or inf.px_count_visib < min_px:
                    continue
                out.append(Instance(sdir, sid, im_id, gt_id, gt.obj_id, inf.bbox_visib, inf.visib_fract,
                                    gt.R, gt.t, cams[im_id].K))
    return out


def check_primitives(dataset: str | Path, split: str, instances: list[Instance]) -> None:
    """Check that every instance has its three primitive images.

    Raises:
        MissingPrimitivesError: one is missing (the message names the command to make
            them).
    """
    for inst in instances:
        for a in AXES:
            p = image_path(inst.scene, f"primitive_{a}", inst.im_id, inst.gt_id)
            if not p.is_file():
                raise MissingPrimitivesError(
                    f"{p}: primitive image missing; make them with "
                    f"`datagen primitives --dataset {dataset} --split {split}`")


def crop_camera(K: np.ndarray, box: np.ndarray, size: int) -> np.ndarray:
    """The camera whose image is the crop: ``K`` followed by :func:`model.crop.to_crop`.

    Args:
        K: (3, 3) intrinsic matrix of the full image, px.
        box: crop box ``(u0, v0, side)``, px.
        size: crop side, px.

    Returns:
        (3, 3) intrinsic matrix, crop px.
    """
    u0, v0, side = (float(v) for v in box)
    s = size / side
    return np.array([[s, 0.0, -s * u0], [0.0, s, -s * v0], [0.0, 0.0, 1.0]]) @ np.asarray(K, np.float64)


def keypoint_targets(R: np.ndarray, t: np.ndarray, K: np.ndarray, diameter: float, box: np.ndarray,
                     size: int) -> np.ndarray:
    """Primitive keypoints of a pose in crop pixels.

    Args:
        R: (3, 3) model-to-camera rotation.
        t: (3,) model-to-camera translation, mm.
        K: (3, 3) intrinsic matrix, px.
        diameter: object diameter, mm.
        box: crop box ``(u0, v0, side)``, px.
        size: crop side, px.

    Returns:
        (3, 14, 2) keypoints, crop px.
    """
    kp = project(transform(R, t, keypoints_3d(diameter).reshape(-1, 3)), K).reshape(3, -1, 2)
    return to_crop(kp, box, size)


def load_augmenter(path: Path | None) -> Augmenter | None:
    """The datagen augmentation pipeline of a config file, or None."""
    return None if path is None else build_augmenter(load_augment_config(path))


def crop_item(rgb: np.ndarray, prims: np.ndarray, kp: np.ndarray, box: np.ndarray, index: int
              ) -> dict[str, torch.Tensor]:
    """A training item (see :class:`CropDataset`).

    Args:
        rgb: (S, S, 3) uint8 RGB crop.
        prims: (3, S, S, 3) uint8 primitive crops.
        kp: (3, 14, 2) keypoints, crop px.
        box: ``(u0, v0, side)``, px.
        index: the instance index.

    Returns:
        The item's tensors.
    """
    return {
        "crop": torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255),
        "primitives": torch.from_numpy(prims).permute(0, 3, 1, 2).float().div_(255),
        "keypoints": torch.from_numpy(kp.astype(np.float32)),
        "box": torch.from_numpy(box),
        "index": torch.tensor(index),
    }


class CropDataset(Dataset):
    """Crops of one object for the pose network.

    Item: dict with ``crop`` (3, S, S) float32 RGB in [0, 1]; ``primitives`` (3 axes, 3, S, S)
    float32 in [0, 1]; ``keypoints`` (3, 14, 2) float32 crop px; ``box`` (3,) float64
    (u0, v0, side) px; ``index`` the instance index. ``train=True`` jitters the crop and
    augments the RGB; the randomness of item ``i`` comes from (seed, epoch, i) only, so it
    does not depend on DataLoader workers (call :meth:`set_epoch` each epoch).
    """

    def __init__(self, dataset: str | Path, split: str, obj_id: int, cfg: DataConfig, train: bool = True,
                 seed: int = 0, max_samples: int | None = None) -> None:
        self.dataset, self.split, self.obj_id = Path(dataset), split, obj_id
        self.cfg, self.train, self.seed, self.epoch = cfg, train, seed, 0
        infos = read_models_info(models_dir(dataset) / "models_info.json")
        if obj_id not in infos:
            raise KeyError(f"{models_dir(dataset) / 'models_info.json'}: unknown object id {obj_id}")
        self.diameter = infos[obj_id].diameter
        self.instances = index_instances(dataset, split, [obj_id], cfg.min_visib_fract, cfg.min_px)
        if not self.instances:
            raise FormatError(split_dir(dataset, split), None,
                              f"no instance of object {obj_id} with visib_fract >= {cfg.min_visib_fract}")
        if max_samples is not None and len(self.instances) > max_samples:
            keep = np.random.default_rng(seed).choice(len(self.instances), max_samples, replace=False)
            self.instances = [self.instances[i] for i in sorted(keep)]
        self.symmetries = None
        if cfg.symmetry == "canonical" and infos[obj_id].is_symmetric:
            self.symmetries = symmetry_transforms(infos[obj_id])[0]
        else:
            check_primitives(dataset, split, self.instances)
        self._labeler = None  # made on first use, in the worker process
        self.augment = load_augmenter(cfg.augment) if train else None

    def set_epoch(self, epoch: int) -> None:
        """Seed the jitter and augmentation of the next pass."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.instances)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        inst, c, S = self.instances[i], self.cfg, self.cfg.crop_size
        rng = np.random.default_rng([self.seed, self.epoch, i]) if self.train else None
        box = crop_box(inst.bbox_visib, c.box_scale, rng, c.shift, c.zoom)
        rgb = crop_image(read_rgb(image_path(inst.scene, "rgb", inst.im_id)), box, S)
        if self.augment is not None and rng is not None:
            mask = crop_image(read_mask(image_path(inst.scene, "mask_visib", inst.im_id, inst.gt_id))
                              .astype(np.uint8), box, S, nearest=True) > 0
            rgb = self.augment(rgb, mask, rng)
        if self.symmetries is None:
            prims = np.stack([crop_image(read_primitive(image_path(inst.scene, f"primitive_{a}", inst.im_id,
                                                                     inst.gt_id)), box, S) for a in AXES])
            R = inst.R
        else:
            R = canonical_rotations(inst.R[None], self.symmetries, inst.t[None])[0]
            prims = self.primitives_at(R, inst.t, crop_camera(inst.K, box, S))
        kp = keypoint_targets(R, inst.t, inst.K, self.diameter, box, S)
        return crop_item(rgb, prims, kp, box, i)

    def primitives_at(self, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
        """The three primitive images of the object at a pose, rasterized at crop size
        (:meth:`datagen.labels.Labeler.primitive_images`: the geometry of ``datagen render``'s).

        Args:
            R: (3, 3) model-to-camera rotation.
            t: (3,) mm.
            K: (3, 3) the crop's camera, px (:func:`crop_camera`).

        Returns:
            (3, S, S, 3) uint8.
        """
        if self._labeler is None:
            from datagen.labels import Labeler

            S = self.cfg.crop_size
            self._labeler = Labeler(S, S)
            self._labeler.add_primitive(self.obj_id, self.diameter)
        return self._labeler.primitive_images(self.obj_id, R, t, K)


def class_map(scene: Path, im_id: int, obj_ids: list[int], gts: list, shape: tuple[int, int]) -> np.ndarray:
    """Class label image of a scene image.

    Args:
        scene: the scene folder.
        im_id: image id.
        obj_ids: the classes' objects.
        gts: the image's GT poses (scene_gt order).
        shape: (H, W).

    Returns:
        (H, W) int64 labels: 0 background, 1 + obj_ids.index(obj) on each visible mask
        (visible masks of a datagen scene never overlap; elsewhere the later instance
        wins).
    """
    out = np.zeros(shape, np.int64)
    for gt_id, gt in enumerate(gts):
        if gt.obj_id in obj_ids:
            m = read_mask(image_path(scene, "mask_visib", im_id, gt_id))
            out[m] = 1 + obj_ids.index(gt.obj_id)
    return out


class SegDataset(Dataset):
    """Full images for the segmentation network, resized to (width, height).

    Item: ``image`` (3, height, width) float32 RGB in [0, 1] (augmented when ``augment``),
    ``labels`` (height, width) int64 classes (0 background, 1 + index in ``obj_ids``).
    """

    def __init__(self, dataset: str | Path, split: str, obj_ids: list[int], width: int, height: int,
                 augment: Augmenter | None = None, seed: int = 0) -> None:
        self.obj_ids, self.width, self.height = list(obj_ids), width, height
        self.augment, self.seed, self.epoch = augment, seed, 0
        self.images: list[tuple[Path, int, list]] = []
        for sid in list_scenes(dataset, split):
            sdir = scene_dir(dataset, split, sid)
            for im_id, gts in sorted(read_scene_gt(sdir / "scene_gt.json").items()):
                self.images.append((sdir, im_id, gts))
        if not self.images:
            raise FormatError(split_dir(dataset, split), None, "no annotated image")

    def set_epoch(self, epoch: int) -> None:
        """Seed the augmentation of the next pass."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        sdir, im_id, gts = self.images[i]
        rgb = read_rgb(image_path(sdir, "rgb", im_id))
        labels = class_map(sdir, im_id, self.obj_ids, gts, rgb.shape[:2])
        if self.augment is not None:
            rgb = self.augment(rgb, labels > 0, np.random.default_rng([self.seed, self.epoch, i]))
        rgb = cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA)
        labels = cv2.resize(labels.astype(np.uint8), (self.width, self.height), interpolation=cv2.INTER_NEAREST)
        return {"image": torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255),
                "labels": torch.from_numpy(labels.astype(np.int64))}
