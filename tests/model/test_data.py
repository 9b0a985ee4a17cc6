"""Training crops: targets agree with the rendered primitive images; clear errors."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from evaluation.bop import image_path, read_rgb
from model.config import DataConfig
from model.crop import crop_box, crop_image, to_crop, to_image
from model.data import CropDataset, MissingPrimitivesError, SegDataset, crop_camera

from .conftest import OBJ_IDS


def test_crop_maps_points_and_pixels_consistently():
    """A single lit pixel lands where to_crop sends its centre; to_image inverts to_crop."""
    img = np.zeros((100, 120), np.float32)
    img[40, 70] = 1.0
    box = np.array([50.0, 20.0, 40.0])  # 40 px square at (50, 20) -> 80 x 80 crop (2x)
    c = crop_image(img, box, 80, nearest=True)
    ys, xs = np.nonzero(c)  # the pixel [70, 71) x [40, 41) covers crop [40, 42) x [40, 42)
    assert set(xs) == {40, 41} and set(ys) == {40, 41}
    centre = to_crop(np.array([70.5, 40.5]), box, 80)
    assert centre == pytest.approx([41.0, 41.0])
    pts = np.random.default_rng(0).uniform(0, 100, (5, 2))
    assert to_image(to_crop(pts, box, 64), box, 64) == pytest.approx(pts)


def test_crop_box_is_centred_without_jitter_and_bounded_with():
    box = crop_box((10, 20, 30, 50), scale=1.2)
    assert box == pytest.approx([10 + 15 - 30, 20 + 25 - 30, 60])
    rng = np.random.default_rng(1)
    for _ in range(50):
        u0, v0, side = crop_box((10, 20, 30, 50), 1.2, rng, shift=0.1, zoom=0.15)
        assert 0.85 * 60 <= side <= 1.15 * 60
        assert abs(u0 + side / 2 - 25) <= 0.1 * side + 1e-9 and abs(v0 + side / 2 - 45) <= 0.1 * side + 1e-9


def _silhouette(kp_axis: np.ndarray, axis: int, size: int) -> np.ndarray:
    """The one-axis primitive is the box [-15, 105] u along the axis x [-15, 15]^2 u, a convex
    body: its image is the convex hull of its 8 corners = the 4 cube corners at -15 u on the
    axis (keypoints 1-8 in product order) and the 4 tip-face corners (keypoints 10-13)."""
    back = [1 + k for k in range(8) if not (k >> (2 - axis)) & 1]
    pts = np.concatenate([kp_axis[back], kp_axis[10:14]])
    hull = cv2.convexHull((pts * 16).round().astype(np.int32).reshape(-1, 1, 2))
    m = np.zeros((size, size), np.uint8)
    cv2.fillConvexPoly(m, hull, 1, lineType=cv2.LINE_8, shift=4)
    return m > 0


@pytest.mark.parametrize("obj_id", OBJ_IDS)
def test_keypoint_targets_outline_the_primitive_images(crop_set, obj_id):
    ds = CropDataset(crop_set, "train_pbr", obj_id, DataConfig(augment=None, min_visib_fract=0.1), train=True,
                     seed=2)
    assert len(ds) >= 2
    for i in range(len(ds)):
        item = ds[i]
        assert item["crop"].shape == (3, 64, 64) and item["primitives"].shape == (3, 3, 64, 64)
        assert item["keypoints"].shape == (3, 14, 2)
        prims, kp = item["primitives"].numpy(), item["keypoints"].numpy().astype(np.float64)
        # one pixel of the full image (side / 64 of the crop) blurs each edge of the label
        tol = int(np.ceil(64 / float(item["box"][2]))) + 1
        kernel = np.ones((2 * tol + 1, 2 * tol + 1), np.uint8)
        inst = ds.instances[i]
        h, w = read_rgb(image_path(inst.scene, "rgb", inst.im_id)).shape[:2]
        in_image = crop_image(np.ones((h, w), np.uint8), item["box"].numpy(), 64, nearest=True) > 0
        in_image = cv2.erode(in_image.astype(np.uint8), kernel) > 0  # labels end at the image border
        for a in range(3):
            drawn = prims[a].max(0) > 0.5
            hull = _silhouette(kp[a] - 0.5, a, 64)  # pixel centres at +0.5: array coordinates
            grown = cv2.dilate(hull.astype(np.uint8), kernel) > 0
            shrunk = cv2.erode(hull.astype(np.uint8), kernel) > 0
            assert drawn.sum() > 0 and np.all(grown[drawn]), (i, a)
            assert np.all(drawn[shrunk & in_image]), (i, a)
            # the bar's own colour is where the bar is
            colour = prims[a][a] > 0.5
            assert (colour & drawn).sum() >= 0.5 * drawn.sum()


def test_the_crop_camera_rasterizes_what_the_cropped_primitive_images_show(crop_set):
    """Primitives rasterized in the crop's camera (crop_camera) against datagen render's
    full-image primitives cropped (bilinear): the same pixels but within one full-image
    pixel (side / 64 of the crop, + 1) of an edge, for every instance and axis of the hex
    nut, at the raw GT pose."""
    ds = CropDataset(crop_set, "train_pbr", 5, DataConfig(augment=None, min_visib_fract=0.1, symmetry="raw"),
                     train=True, seed=3)
    for i in range(len(ds)):
        item, inst = ds[i], ds.instances[i]
        box = item["box"].numpy()
        tol = int(np.ceil(64 / float(box[2]))) + 1
        kernel = np.ones((2 * tol + 1, 2 * tol + 1), np.uint8)
        drawn = ds.primitives_at(inst.R, inst.t, crop_camera(inst.K, box, 64))  # (3, 64, 64, 3) uint8
        h, w = read_rgb(image_path(inst.scene, "rgb", inst.im_id)).shape[:2]
        in_image = crop_image(np.ones((h, w), np.uint8), box, 64, nearest=True) > 0
        in_image = cv2.erode(in_image.astype(np.uint8), kernel) > 0
        for a in range(3):
            cropped = item["primitives"][a].numpy().max(0) > 0.5
            mine = (drawn[a].max(-1) > 127).astype(np.uint8)
            edges = (cv2.dilate(mine, kernel) > 0) & ~(cv2.erode(mine, kernel) > 0)
            differ = (cropped ^ (mine > 0)) & in_image & ~edges
            assert mine.sum() > 0 and not differ.any(), (i, a, int(differ.sum()))


def test_the_crop_camera_of_a_64_px_box_is_a_shift_of_the_image_camera(crop_set):
    """A box of side 64 at integer (u0, v0): the crop is a pixel shift of the image
    (scale 1), so the primitives rasterized in the crop camera equal those rasterized in
    the image camera and shifted, pixel for pixel."""
    from datagen.labels import Labeler

    ds = CropDataset(crop_set, "train_pbr", 10, DataConfig(augment=None, min_visib_fract=0.1), train=False)
    inst = ds.instances[0]
    h, w = read_rgb(image_path(inst.scene, "rgb", inst.im_id)).shape[:2]
    full = Labeler(w, h)
    full.add_primitive(10, ds.diameter)
    image = full.primitive_images(10, inst.R, inst.t, inst.K)  # (3, h, w, 3)
    x, y, bw, bh = inst.bbox_visib
    box = np.array([float(x + bw // 2 - 32), float(y + bh // 2 - 32), 64.0])
    shifted = np.stack([crop_image(image[a], box, 64) for a in range(3)])
    mine = ds.primitives_at(inst.R, inst.t, crop_camera(inst.K, box, 64))
    assert mine.max() > 0 and np.array_equal(mine, shifted)


def test_canonical_targets_of_a_symmetric_object_do_not_depend_on_its_twin_pose(crop_set):
    """The hex nut's GT rotation replaced by each of its symmetric twins R S_k (the same
    surface, so the same image): symmetry canonical gives the same primitive images and
    keypoints for every twin, raw gives other ones (the twins' primitives differ)."""
    import dataclasses

    from evaluation.bop import read_models_info
    from evaluation.geometry.symmetry import symmetry_transforms

    info = read_models_info(crop_set / "models" / "models_info.json")[5]
    sym_R = symmetry_transforms(info)[0]
    assert len(sym_R) == 6
    for mode in ("canonical", "raw"):
        ds = CropDataset(crop_set, "train_pbr", 5, DataConfig(augment=None, min_visib_fract=0.1, symmetry=mode),
                         train=False)
        inst = ds.instances[0]
        items = []
        for S in sym_R:
            ds.instances[0] = dataclasses.replace(inst, R=inst.R @ S)
            items.append(ds[0] if mode == "canonical" else ds.primitives_at(
                inst.R @ S, inst.t, crop_camera(inst.K, ds[0]["box"].numpy(), 64)))
        if mode == "canonical":
            for it in items[1:]:
                assert np.array_equal(it["primitives"].numpy(), items[0]["primitives"].numpy())
                assert np.allclose(it["keypoints"].numpy(), items[0]["keypoints"].numpy(), atol=1e-3)
        else:
            assert sum(not np.array_equal(it, items[0]) for it in items[1:]) >= 4


def test_jitter_and_augmentation_depend_on_seed_epoch_and_index_only(crop_set):
    cfg = DataConfig()
    a = CropDataset(crop_set, "train_pbr", 10, cfg, train=True, seed=4)
    b = CropDataset(crop_set, "train_pbr", 10, cfg, train=True, seed=4)
    b[1]  # order of access does not matter
    assert np.array_equal(a[0]["crop"].numpy(), b[0]["crop"].numpy())
    b.set_epoch(1)
    assert not np.array_equal(a[0]["box"].numpy(), b[0]["box"].numpy())


def test_missing_primitives_name_the_command(crop_set, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(crop_set, ds)
    shutil.rmtree(ds / "train_pbr" / "000001" / "primitive_y")
    with pytest.raises(MissingPrimitivesError, match=r"primitive_y.*datagen primitives --dataset .* --split train_pbr"):
        CropDataset(ds, "train_pbr", 10, DataConfig())


def test_unknown_object_is_a_key_error(crop_set):
    with pytest.raises(KeyError, match="unknown object id 99"):
        CropDataset(crop_set, "train_pbr", 99, DataConfig())


def test_segmentation_labels_follow_the_visible_masks(crop_set):
    ds = SegDataset(crop_set, "train_pbr", list(OBJ_IDS), 256, 192)
    item = ds[0]
    labels = item["labels"].numpy()
    assert item["image"].shape == (3, 192, 256) and set(np.unique(labels)) <= {0, 1, 2}
    from evaluation.bop import read_mask, read_scene_gt
    scene = crop_set / "train_pbr" / "000000"
    gts = read_scene_gt(scene / "scene_gt.json")[0]
    for gt_id, gt in enumerate(gts):
        m = read_mask(scene / "mask_visib" / f"000000_{gt_id:06d}.png")
        assert np.all(labels[m] == 1 + OBJ_IDS.index(gt.obj_id))
