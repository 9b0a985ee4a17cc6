"""``datagen gtinfo``: masks and scene_gt_info.json of an existing BOP split.

Expected values come from the geometry by hand (square plates parallel to the image
plane: the silhouette is the projected square, pixel (x, y) samples (x + 0.5, y + 0.5))
and from properties that must hold on real LM-O data, never from a previous run.
"""

from __future__ import annotations

import functools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from datagen.gtinfo import write_gt_info
from evaluation import bop
from tests.cli import run

W, H = 64, 48
K100 = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])  # the principal point at the image centre
K50 = np.array([[50.0, 0, 4], [0, 50.0, 24], [0, 0, 1]])  # principal point near the left border
I3 = np.eye(3)
GT_INFO_KEYS = {"bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib", "visib_fract"}


def plate(hx: float, hy: float) -> tuple[np.ndarray, np.ndarray]:
    """A rectangle [-hx, hx] x [-hy, hy] in the model's z = 0 plane (two triangles)."""
    v = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def rect(x0: int, x1: int, y0: int, y1: int) -> np.ndarray:
    """(H, W) bool, columns x0..x1 and rows y0..y1 inclusive."""
    m = np.zeros((H, W), bool)
    m[y0:y1 + 1, x0:x1 + 1] = True
    return m


# Objects: 1 = 20 x 20 mm plate, 2 = 10 x 10 mm, 3 = 60 x 38 mm.
MODELS = {1: plate(10, 10), 2: plate(5, 5), 3: plate(30, 19)}


def _images() -> dict[int, tuple[np.ndarray, list[tuple[int, np.ndarray]], np.ndarray | None]]:
    """im_id -> (K, [(obj_id, t)], depth mm or None); all rotations identity."""
    # Image 1: plate 1 at z = 195 mm: u in 32 +- 100 * 10 / 195 = (26.87, 37.13) -> columns 27..36,
    # v in 24 +- 5.13 -> rows 19..28: 100 px. Real depth: columns 0..31 a surface at 150 mm (45 mm
    # in front: hidden), columns 32..63 at 300 mm (behind: visible), rows 19-20 of columns 0..31
    # missing (0: visible in BOP19).
    d1 = np.zeros((H, W))
    d1[:, :32], d1[:, 32:] = 150, 300
    d1[19:21, :32] = 0
    # Image 2: the same plate, a surface at 185 mm everywhere: 10 mm in front of it (times the
    # pixel's ray length factor, <= 1.0025 here): visible at delta 15, hidden at delta 5.
    d2 = np.full((H, W), 185.0)
    # Image 3: plate 3 at (40, 0, 95), K50: u in 4 + 50 * (10 .. 70) / 95 = (9.26, 40.84) ->
    # columns 9..40, v in 24 +- 50 * 19 / 95 = (14, 34) -> rows 14..33. Real depth 82 mm, 13 mm
    # in front in z, but BOP compares distances: 13 * f with f = sqrt(1 + a^2 + b^2) up to 1.34.
    d3 = np.full((H, W), 82.0)
    return {
        1: (K100, [(1, [0, 0, 195])], d1),
        2: (K100, [(1, [0, 0, 195])], d2),
        3: (K50, [(3, [40, 0, 95])], d3),
        # Image 4, no depth: plate 1 at x = -58.5: u in 32 + 100 * (-68.5 .. -48.5) / 195 =
        # (-3.13, 7.13) -> columns -3..6: 70 px in the image, 100 in all, rows 19..28.
        4: (K100, [(1, [-58.5, 0, 195])], None),
        # Images 5 and 6, no depth: plate 1 at z = 195 (columns 27..36) and plate 2 nearer, at
        # (4.875, 0, 97.5): u in 32 + 100 * (-0.125 .. 9.875) / 97.5 = (31.87, 42.13) -> columns
        # 32..41, v in 24 +- 5.13 -> rows 19..28. Both orders of the GT list.
        5: (K100, [(1, [0, 0, 195]), (2, [4.875, 0, 97.5])], None),
        6: (K100, [(2, [4.875, 0, 97.5]), (1, [0, 0, 195])], None),
    }


def make_dataset(root: Path) -> Path:
    """The synthetic dataset above (BOP layout, split 'test', scene 1); returns its scene dir."""
    mdir = root / "models"
    for i, (v, f) in MODELS.items():
        bop.save_model(bop.model_path(mdir, i), v, f)
    bop.write_models_info(mdir / "models_info.json", {i: bop.compute_model_info(v) for i, (v, f) in MODELS.items()})
    bop.write_camera_json(root / "camera.json", bop.DatasetCamera(W, H, K100, 1.0))
    sdir = bop.scene_dir(root, "test", 1)
    gt, cams = {}, {}
    for im_id, (K, objs, depth) in _images().items():
        gt[im_id] = [bop.GtPose(i, I3, np.array(t, float)) for i, t in objs]
        cams[im_id] = bop.CameraInfo(K=K, depth_scale=1.0)
        if depth is not None:
            bop.write_depth(bop.image_path(sdir, "depth", im_id), depth, 1.0)
    bop.write_scene_gt(sdir / "scene_gt.json", gt)
    bop.write_scene_camera(sdir / "scene_camera.json", cams)
    return sdir


def masks(sdir: Path, im_id: int, gt_id: int) -> tuple[np.ndarray, np.ndarray]:
    return (bop.read_mask(bop.image_path(sdir, "mask", im_id, gt_id)),
            bop.read_mask(bop.image_path(sdir, "mask_visib", im_id, gt_id)))


def tight_bbox(m: np.ndarray) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(m)
    if len(xs) == 0:
        return (-1, -1, -1, -1)
    return (int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min()))


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("synthetic")
    sdir = make_dataset(root)
    calls = []
    s = write_gt_info(root, "test", progress=lambda done, total: calls.append((done, total)))
    assert (s.scenes_written, s.scenes_skipped, s.images, s.instances) == (1, 0, 6, 8)
    assert calls[-1] == (6, 6)
    return root, sdir


# -- (2) analytic visibility against a real depth image --------------------------------


def test_depth_visibility_by_hand(synthetic):
    _, sdir = synthetic
    info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")[1][0]
    mask, visib = masks(sdir, 1, 0)
    assert np.array_equal(mask, rect(27, 36, 19, 28))
    expected = rect(32, 36, 19, 28) | rect(27, 31, 19, 20)  # behind the surface, or depth missing
    assert np.array_equal(visib, expected)
    assert info == bop.GtInfo(bbox_obj=(27, 19, 9, 9), bbox_visib=(27, 19, 9, 9), px_count_all=100,
                              px_count_valid=90, px_count_visib=60, visib_fract=0.6)
    info2 = bop.read_scene_gt_info(sdir / "scene_gt_info.json")[2][0]
    assert (info2.px_count_visib, info2.visib_fract, info2.bbox_visib) == (100, 1.0, (27, 19, 9, 9))


def test_visibility_compares_distances_not_depths(synthetic):
    """The plate is 13 mm behind the measured surface in z; the distance difference 13 f
    (f = ray length per unit z at the pixel) exceeds delta = 15 where f > 15 / 13."""
    _, sdir = synthetic
    mask, visib = masks(sdir, 3, 0)
    assert np.array_equal(mask, rect(9, 40, 14, 33))
    ys, xs = np.mgrid[0:H, 0:W]
    f = np.sqrt(1 + ((xs - 4) / 50.0) ** 2 + ((ys - 24) / 50.0) ** 2)
    near = 13 * f[mask]
    assert np.abs(near - 15).min() > 5e-4  # no pixel near the threshold (integer grid)
    expected = mask & (13 * f <= 15)
    assert 0 < expected.sum() < mask.sum()  # a z-depth test would keep all 640 px
    assert np.array_equal(visib, expected)
    info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")[3][0]
    assert (info.px_count_all, info.px_count_valid, info.px_count_visib) == (640, 640, int(expected.sum()))
    assert info.bbox_visib == tight_bbox(expected) and info.bbox_obj == (9, 14, 31, 19)


def test_delta_option(tmp_path):
    root = tmp_path / "d"
    sdir = make_dataset(root)
    write_gt_info(root, "test", delta=5.0)
    info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")
    # 10 mm (x <= 1.0025) in front: hidden at delta 5; image 1's columns behind stay visible
    assert (info[2][0].px_count_visib, info[2][0].bbox_visib, info[2][0].bbox_obj) == (0, (-1,) * 4, (-1,) * 4)
    assert info[2][0].visib_fract == 0.0 and info[2][0].px_count_all == 100
    assert info[1][0].px_count_visib == 60
    assert not masks(sdir, 2, 0)[1].any()


def test_truncated_object_keeps_its_full_box_and_count(synthetic):
    _, sdir = synthetic
    mask, visib = masks(sdir, 4, 0)
    assert np.array_equal(mask, rect(0, 6, 19, 28)) and np.array_equal(visib, mask)
    info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")[4][0]
    assert info == bop.GtInfo(bbox_obj=(-3, 19, 9, 9), bbox_visib=(0, 19, 6, 9), px_count_all=100,
                              px_count_valid=70, px_count_visib=70, visib_fract=0.7)


# -- (3) without depth: z-buffer among the GT instances -----------------------------------


@pytest.mark.parametrize("im_id, far, near", [(5, 0, 1), (6, 1, 0)])
def test_zbuffer_without_depth(synthetic, im_id, far, near):
    _, sdir = synthetic
    m_far, v_far = masks(sdir, im_id, far)
    m_near, v_near = masks(sdir, im_id, near)
    assert np.array_equal(m_far, rect(27, 36, 19, 28)) and np.array_equal(m_near, rect(32, 41, 19, 28))
    assert np.array_equal(v_far, m_far & ~m_near) and np.array_equal(v_near, m_near)
    info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")[im_id]
    assert info[far] == bop.GtInfo(bbox_obj=(27, 19, 9, 9), bbox_visib=(27, 19, 4, 9), px_count_all=100,
                                   px_count_valid=100, px_count_visib=50, visib_fract=0.5)
    assert info[near] == bop.GtInfo(bbox_obj=(32, 19, 9, 9), bbox_visib=(32, 19, 9, 9), px_count_all=100,
                                    px_count_valid=100, px_count_visib=100, visib_fract=1.0)


def test_written_format(synthetic):
    _, sdir = synthetic
    raw = json.loads((sdir / "scene_gt_info.json").read_text())
    assert sorted(raw) == ["1", "2", "3", "4", "5", "6"] and [len(raw[k]) for k in sorted(raw)] == [1] * 4 + [2] * 2
    assert all(set(e) == GT_INFO_KEYS for v in raw.values() for e in v)
    assert all(isinstance(e["px_count_all"], int) and len(e["bbox_obj"]) == 4 for v in raw.values() for e in v)
    assert not list(sdir.rglob(".*tmp*"))  # no temporary files left


# -- (1) real LM-O: properties that must hold ---------------------------------------------

LMO_IMAGES = (3, 368, 691)  # 3 has real depth; 368 and 691 have objects cut by the top border


@pytest.fixture(scope="module")
def lmo_small(lmo_dev, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of lmo-dev with three images of its scene 2, gt_info computed."""
    root = tmp_path_factory.mktemp("lmo")
    shutil.copytree(lmo_dev / "models", root / "models")
    shutil.copy(lmo_dev / "camera.json", root / "camera.json")
    src, sdir = lmo_dev / "test" / "000002", root / "test" / "000002"
    gt = bop.read_scene_gt(src / "scene_gt.json")
    cams = bop.read_scene_camera(src / "scene_camera.json")
    bop.write_scene_gt(sdir / "scene_gt.json", {i: gt[i] for i in LMO_IMAGES})
    bop.write_scene_camera(sdir / "scene_camera.json", {i: cams[i] for i in LMO_IMAGES})
    for i in LMO_IMAGES:
        for kind in ("depth", "rgb"):
            p = bop.image_path(src, kind, i)
            if p.is_file():
                (sdir / kind).mkdir(exist_ok=True)
                shutil.copy(p, sdir / kind / p.name)
    assert [bop.image_path(sdir, "depth", i).is_file() for i in LMO_IMAGES] == [True, False, False]
    s = write_gt_info(root, "test")
    assert (s.images, s.instances) == (3, sum(len(gt[i]) for i in LMO_IMAGES))
    return root


@functools.cache
def _mesh(path: Path):
    return bop.load_model(path)


def _lmo(root: Path):
    sdir = root / "test" / "000002"
    return (sdir, bop.read_scene_gt(sdir / "scene_gt.json"), bop.read_scene_camera(sdir / "scene_camera.json"),
            bop.read_scene_gt_info(sdir / "scene_gt_info.json"))


def test_lmo_counts_boxes_and_masks_agree(lmo_small):
    sdir, gt, cams, info = _lmo(lmo_small)
    mdir = lmo_small / "models"
    assert sorted(info) == list(LMO_IMAGES) and all(len(info[i]) == len(gt[i]) for i in gt)
    n_cut = 0
    for im_id, poses in gt.items():
        K = cams[im_id].K
        for gt_id, (g, e) in enumerate(zip(poses, info[im_id], strict=True)):
            mask, visib = masks(sdir, im_id, gt_id)
            assert not (visib & ~mask).any()
            assert e.px_count_visib == visib.sum() and 0 <= e.visib_fract <= 1
            assert e.visib_fract == pytest.approx(e.px_count_visib / e.px_count_all)
            assert e.px_count_valid <= mask.sum() <= e.px_count_all
            assert e.bbox_visib == tight_bbox(visib)
            # the whole silhouette's box from the projected model vertices: a pixel x is
            # covered only if umin <= x + 0.5 <= umax; the extreme vertices are a pixel or so away
            v = _mesh(bop.model_path(mdir, g.obj_id)).vertices @ g.R.T + g.t
            uv = (v @ K.T)[:, :2] / v[:, 2:]
            lo, hi = np.ceil(uv.min(0) - 0.5), np.floor(uv.max(0) - 0.5)
            x, y, w, h = e.bbox_obj
            assert lo[0] <= x <= lo[0] + 2 and lo[1] <= y <= lo[1] + 2
            assert hi[0] - 2 <= x + w <= hi[0] and hi[1] - 2 <= y + h <= hi[1]
            if x >= 0 and y >= 0 and x + w < 640 and y + h < 480:
                assert e.px_count_all == mask.sum() and e.bbox_obj == tight_bbox(mask)
            else:
                n_cut += 1
                assert e.px_count_all > mask.sum()
    assert n_cut >= 2  # the driller of 368 and the eggbox of 691 leave the image at the top


def test_lmo_depth_visibility(lmo_small):
    """Image 3 has real depth. On the silhouette: missing depth is visible; a measurement
    at or beyond the object's farthest vertex (z) is visible; one nearer than its nearest
    vertex minus delta is hidden (the ray factor is the same for both depths). And pixel
    for pixel, BOP19's rule on distances (bop_toolkit's depth_im_to_dist_im: integer
    pixel coordinates) from a render of the object alone."""
    from evaluation.raster import CpuRenderer

    sdir, gt, cams, info = _lmo(lmo_small)
    K = cams[3].K
    depth = bop.read_depth(bop.image_path(sdir, "depth", 3), cams[3].depth_scale)
    ys, xs = np.mgrid[0:480, 0:640]
    a, b = (xs - K[0, 2]) / K[0, 0], (ys - K[1, 2]) / K[1, 1]

    def dist(d):
        d = d.astype(np.float64)
        return np.sqrt((a * d) ** 2 + (b * d) ** 2 + d ** 2)

    bound = {}
    with CpuRenderer(640, 480) as ren:
        for gt_id, (g, e) in enumerate(zip(gt[3], info[3], strict=True)):
            mask, visib = masks(sdir, 3, gt_id)
            mesh = _mesh(bop.model_path(lmo_small / "models", g.obj_id))
            z = (mesh.vertices @ g.R.T + g.t)[:, 2]
            assert e.px_count_valid == (mask & (depth > 0)).sum()
            must = mask & ((depth == 0) | (depth >= z.max()))
            never = mask & (depth > 0) & (depth < z.min() - 15 - 1e-3)
            assert not (must & ~visib).any() and not (never & visib).any()
            bound[g.obj_id] = 1 - never.sum() / e.px_count_all
            assert e.visib_fract <= bound[g.obj_id]
            ren.add_model(g.obj_id, mesh.vertices, mesh.faces)
            d_obj = ren.render_depth(g.obj_id, g.R, g.t, K)
            assert np.array_equal(mask, d_obj > 0)
            diff = dist(d_obj).astype(np.float32) - dist(depth).astype(np.float32)
            assert np.array_equal(visib, ((diff <= 15) | (depth == 0)) & (d_obj > 0))
    # the ape (1) is mostly hidden: most of its silhouette measures > 15 mm in front of its
    # nearest point, and so is a good part of the eggbox (10)
    assert bound[1] < 0.5 and bound[10] < 0.8


def test_lmo_zbuffer_images_cover_every_silhouette_pixel(lmo_small):
    """Without depth every covered pixel is visible for the nearest instance(s)."""
    sdir, gt, _, info = _lmo(lmo_small)
    for im_id in (368, 691):
        ms = [masks(sdir, im_id, k) for k in range(len(gt[im_id]))]
        union_m = np.logical_or.reduce([m for m, _ in ms])
        union_v = np.logical_or.reduce([v for _, v in ms])
        assert np.array_equal(union_m, union_v)
        assert sum(int(v.sum()) for _, v in ms) - int(union_v.sum()) <= 5  # ties only
        assert all(e.px_count_valid == m.sum() for e, (m, _) in zip(info[im_id], ms, strict=True))


# -- (4) the command line ------------------------------------------------------------------


def _stamps(sdir: Path) -> dict[str, tuple[int, int]]:
    files = [sdir / "scene_gt_info.json", *(sdir / "mask").iterdir(), *(sdir / "mask_visib").iterdir()]
    return {str(p): (p.stat().st_mtime_ns, p.stat().st_ino) for p in files}


def test_cli_runs_skips_and_overwrites(tmp_path):
    root = tmp_path / "ds"
    sdir = make_dataset(root)
    r = run("datagen", "gtinfo", "--dataset", root, "--split", "test")
    assert r.returncode == 0, r.stderr
    assert "8 instances in 6 images" in r.stdout
    assert len(list((sdir / "mask").iterdir())) == len(list((sdir / "mask_visib").iterdir())) == 8
    before = _stamps(sdir)
    assert len(before) == 17
    r = run("datagen", "gtinfo", "--dataset", root, "--split", "test")
    assert r.returncode == 0 and "skipped 1 complete scenes" in r.stdout
    assert _stamps(sdir) == before
    (sdir / "mask_visib" / "000004_000000.png").unlink()  # an incomplete scene is redone
    r = run("datagen", "gtinfo", "--dataset", root, "--split", "test")
    assert r.returncode == 0 and "8 instances" in r.stdout
    after = _stamps(sdir)
    assert set(after) == set(before) and all(after[k][1] != before[k][1] for k in before)
    r = run("datagen", "gtinfo", "--dataset", root, "--split", "test", "--overwrite")
    assert r.returncode == 0 and "8 instances" in r.stdout
    assert all(v[1] != after[k][1] for k, v in _stamps(sdir).items())


def _bad_obj(sdir: Path) -> None:
    d = json.loads((sdir / "scene_gt.json").read_text())
    d["5"][1]["obj_id"] = 99
    (sdir / "scene_gt.json").write_text(json.dumps(d))


def _no_camera(sdir: Path) -> None:
    d = json.loads((sdir / "scene_camera.json").read_text())
    del d["4"]
    (sdir / "scene_camera.json").write_text(json.dumps(d))


def _no_model(sdir: Path) -> None:
    (sdir.parents[1] / "models" / "obj_000002.ply").unlink()


SPOILS = {
    "bad_obj": (_bad_obj, ["scene_gt.json: field '5[1].obj_id'", "unknown object id 99 (models: [1, 2, 3])"]),
    "no_camera": (_no_camera, ["scene_camera.json: field '4'", "image of scene_gt.json has no camera"]),
    "no_model": (_no_model, ["scene_gt.json: field '5[1].obj_id'", "model of object 2 not found", "obj_000002.ply"]),
}


@pytest.mark.parametrize("case", sorted(SPOILS))
def test_bad_input_names_file_and_field_before_writing(tmp_path, case):
    spoil, words = SPOILS[case]
    sdir = make_dataset(tmp_path / "ds")
    spoil(sdir)
    with pytest.raises(bop.FormatError) as e:
        write_gt_info(tmp_path / "ds", "test")
    assert all(w in str(e.value) for w in words) and "\n" not in str(e.value), str(e.value)
    assert not (sdir / "mask").exists() and not (sdir / "scene_gt_info.json").exists()


def test_missing_split(tmp_path):
    make_dataset(tmp_path / "ds")
    with pytest.raises(bop.DatasetNotFoundError, match="split 'train' not found"):
        write_gt_info(tmp_path / "ds", "train")


def test_cli_bad_obj_id_exit_2_one_line(tmp_path):
    root = tmp_path / "ds"
    sdir = make_dataset(root)
    _bad_obj(sdir)
    r = run("datagen", "gtinfo", "--dataset", root, "--split", "test")
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("datagen: error: "), r.stderr
    assert all(w in lines[0] for w in SPOILS["bad_obj"][1]) and str(sdir / "scene_gt.json") in lines[0], lines[0]
    assert not (sdir / "mask").exists()
