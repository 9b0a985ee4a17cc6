"""The on-the-fly crop source (``data.source: online``): exact targets, sampling properties,
determinism, training through it, and one-line errors for bad input."""

from __future__ import annotations

import itertools
import json

import cv2
import numpy as np
import pytest

from datagen.objects import sets
from evaluation import bop
from evaluation.geometry.primitive import keypoints_3d
from evaluation.geometry.symmetry import canonical_rotations
from model.config import ConfigError, load_config
from model.crop import crop_box, crop_image
from model.data import CropDataset, keypoint_targets
from model.online import (
    OnlineConfigError,
    OnlineCrops,
    SheetRenderer,
    distractor_poses,
    random_rotations,
    sheet_poses,
    stable_rotations,
)
from tests.cli import run

from .conftest import REPO

TINY = REPO / "configs" / "model" / "tiny.yaml"
BUILTIN = sets.builtin_root()


def _grow(mask: np.ndarray) -> np.ndarray:
    """The mask dilated by one pixel (8-neighbourhood)."""
    return cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0


def assert_within_one_pixel(a: np.ndarray, b: np.ndarray) -> None:
    """Every pixel of each mask lies within one pixel of the other mask."""
    assert a.any() and b.any()
    assert not (a & ~_grow(b)).any() and not (b & ~_grow(a)).any()


def _online_cfg(**over):
    return load_config(TINY, **{"data.source": "online", "data.online.backgrounds": ["textures"], **over}).data


def test_random_rotations_are_rotations_with_the_haar_mean():
    R = random_rotations(np.random.default_rng(0), 20000)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    # uniform on SO(3): E[R] = 0 (each entry is a mean-zero cosine); 4 sigma of 1/sqrt(3n)
    assert np.abs(R.mean(0)).max() < 4 / np.sqrt(3 * len(R))
    # and the rotation angle has density (1 - cos w) / pi: E[cos w] = -1/2, i.e. E[trace] = 0
    assert abs(np.trace(R, axis1=1, axis2=2).mean()) < 0.05


def test_stable_rotations_see_the_table_from_the_elevation_range_with_a_small_roll():
    # one resting pose Q (model -> table frame, z up): the table normal in the model frame
    # is Q^T e_z, in the camera frame n = R Q^T e_z. A camera at elevation el over the
    # table sees it at n_z = -sin(el) (z is the line of sight), and an in-plane roll phi
    # turns the normal's image direction away from "up" (-y) by phi: atan2(n_x, -n_y).
    Q = random_rotations(np.random.default_rng(1), 1)[0]
    rests = np.eye(4)[None].copy()
    rests[0, :3, :3] = Q
    R = stable_rotations(np.random.default_rng(2), 4000, rests, np.array([1.0]), (30.0, 85.0))
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    n = R @ (Q.T @ np.array([0.0, 0.0, 1.0]))
    el = np.rad2deg(np.arcsin(np.clip(-n[:, 2], -1, 1)))
    assert el.min() >= 30.0 - 1e-9 and el.max() <= 85.0 + 1e-9
    assert el.min() < 31.0 and el.max() > 84.0  # and spans it
    roll = np.rad2deg(np.arctan2(n[:, 0], -n[:, 1]))
    assert np.abs(roll).max() <= 30.0 + 1e-9 and np.abs(roll).max() > 29.0
    # the azimuth is uniform: the model's table-plane axis Q^T e_x, seen in the table
    # frame after the yaw, has every direction; in the camera it averages to ~0 over n
    assert np.abs((R @ (Q.T @ np.array([1.0, 0.0, 0.0])))[:, 0].mean()) < 0.05


def test_sheet_poses_keep_footprints_apart_inside_the_image_and_at_the_distances():
    cfg = _online_cfg().online
    v = bop.load_model(bop.model_path(bop.models_dir(BUILTIN), 10)).vertices
    from evaluation.errors import project, transform
    from model.online import camera_matrix

    K = camera_matrix(cfg)
    R, t = sheet_poses(np.random.default_rng(3), cfg, v, margin=0.0)
    assert len(R) >= 3
    assert (t[:, 2] >= cfg.distance[0]).all() and (t[:, 2] <= cfg.distance[1]).all()
    boxes = [np.r_[uv.min(0), uv.max(0)] for uv in (project(transform(R[k], t[k], v), K) for k in range(len(R)))]
    for b in boxes:
        assert b[0] >= 0 and b[1] >= 0 and b[2] <= cfg.width and b[3] <= cfg.height
    for a, b in itertools.combinations(boxes, 2):
        assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]


@pytest.fixture(scope="module")
def online_like_dataset(crop_set):
    """The renderer set to the camera of the rendered test set, and that set's instances."""
    cam = next(iter(bop.read_scene_camera(bop.scene_dir(crop_set, "train_pbr", 0) / "scene_camera.json").values()))
    w, h = bop.image_size(crop_set, "train_pbr", 0, 0)
    K = cam.K
    assert K[0, 0] == K[1, 1] and K[0, 2] == w / 2 and K[1, 2] == h / 2  # the sheet camera's form
    cfg = _online_cfg(**{"data.online.width": w, "data.online.height": h, "data.online.fx": float(K[0, 0])})
    ds = CropDataset(crop_set, "train_pbr", 10, cfg, train=False)
    ren = SheetRenderer(bop.model_path(bop.models_dir(crop_set), 10), ds.diameter, cfg.online)
    yield ren, ds
    ren.close()


def test_primitives_and_silhouette_agree_with_datagen_render_for_the_same_pose(online_like_dataset):
    """datagen render's primitive images and visible mask of an instance vs the online
    source's for the same pose and camera, both cropped with the same box."""
    ren, ds = online_like_dataset
    checked = 0
    for i, inst in enumerate(ds.instances):
        if inst.visib_fract < 0.99:  # the online instance is never occluded
            continue
        sheet = ren.render_poses(np.random.default_rng(i), inst.R[None], inst.t[None])
        box = crop_box(inst.bbox_visib, 1.2)
        S = 64
        ours = ren.primitive_crops(sheet, 0, box, S)
        theirs = [crop_image(bop.read_primitive(bop.image_path(inst.scene, f"primitive_{a}", inst.im_id,
                                                                 inst.gt_id)), box, S) for a in "xyz"]
        for a in range(3):
            assert_within_one_pixel(ours[a].max(-1) > 127, theirs[a].max(-1) > 127)
        mask = bop.read_mask(bop.image_path(inst.scene, "mask_visib", inst.im_id, inst.gt_id))
        alpha = sheet.rgba[..., 3] > 127
        assert_within_one_pixel(alpha, mask)  # pyrender's pixel grid is the rasterizer's
        x, y, w, h = inst.bbox_visib
        assert np.abs(np.array(sheet.boxes[0]) - [x, y, w, h]).max() <= 1
        checked += 1
    assert checked >= 2


def test_supersampling_box_filters_a_2x2_grid_of_samples_per_pixel():
    """At ``supersample: 2`` a pixel's alpha is the mean of 2 x 2 samples: one of the five
    levels 255 k / 4, partial on the silhouette's edge; the silhouette (alpha > 127) lies
    within one pixel of the single-sample one, and the two covered areas differ by less
    than the edge's pixel count."""
    R = random_rotations(np.random.default_rng(3), 2)
    t = np.array([[-60.0, 0.0, 500.0], [70.0, 10.0, 400.0]])
    alpha = {}
    for ss in (1, 2):
        ren = SheetRenderer(bop.model_path(bop.models_dir(BUILTIN), 10), 110.0,
                            _online_cfg(**{"data.online.supersample": ss}).online)
        alpha[ss] = ren.render_poses(np.random.default_rng(0), R, t).rgba[..., 3].astype(float)
        ren.close()
    assert set(np.unique(alpha[1])) == {0.0, 255.0}
    levels = 255 * np.arange(5) / 4
    assert np.abs(alpha[2][..., None] - levels).min(-1).max() <= 1
    partial = (alpha[2] > 1) & (alpha[2] < 254)
    assert partial.sum() > 20
    one = alpha[1] > 127
    assert_within_one_pixel(alpha[2] > 127, one)
    edge = _grow(one) & _grow(~one)  # the pixels on either side of the boundary
    assert abs(alpha[2].sum() / 255 - one.sum()) < edge.sum()


def test_neighbours_show_in_the_crops_but_never_in_front_of_an_instance():
    """``data.online.distractors``: other objects drawn beside or behind the instances.
    With the same poses and random state, every pixel an instance fully covers is the same
    with and without its neighbours (its materials and lights are drawn first), the
    neighbours add pixels outside the instances, and a neighbour whose bounds reach into
    an instance's box lies wholly behind that instance."""
    cfg = _online_cfg(**{"data.online.distractors": 1.0}).online
    mdir = bop.models_dir(BUILTIN)
    others = [bop.model_path(mdir, o) for o in (1, 5, 8)]
    ren = SheetRenderer(bop.model_path(mdir, 10), 110.0, cfg, distractors=others)
    rng = np.random.default_rng(2)
    checked = behind = 0
    for _ in range(6):
        R, t = sheet_poses(rng, cfg, ren.extent, random_rotations(rng, 48))
        fps = np.array([_bounds(ren.hull, R[k], t[k], ren.K) for k in range(len(R))])
        zmax = np.array([(ren.hull @ R[k][2]).max() + t[k][2] for k in range(len(R))])
        dis = distractor_poses(rng, cfg, fps, zmax, ren.d_hulls)
        assert len(dis) >= len(R) // 2  # one per instance, unless 8 tries all failed
        for j, Rd, td in dis:
            fp = _bounds(ren.d_hulls[j], Rd, td, ren.K)
            over = (fp[0] < fps[:, 2] + 2) & (fps[:, 0] - 2 < fp[2]) & (fp[1] < fps[:, 3] + 2) & (fps[:, 1] - 2 < fp[3])
            zmin = (ren.d_hulls[j] @ Rd[2]).min() + td[2]
            assert not over.any() or zmin > zmax[over].max()
            behind += int(over.any())
        alone = ren.render_poses(np.random.default_rng(0), R, t)
        crowded = ren.render_poses(np.random.default_rng(0), R, t, dis)
        assert crowded.distractors == len(dis) and alone.distractors == 0
        full = alone.rgba[..., 3] == 255
        assert np.array_equal(alone.rgba[full], crowded.rgba[full])
        assert (crowded.rgba[..., 3] > alone.rgba[..., 3]).sum() > 50
        checked += 1
    ren.close()
    assert checked == 6 and behind >= 3


def _bounds(points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(u0, v0, u1, v1) px of the projected points."""
    uv = (points @ R.T + t) @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    return np.r_[uv.min(0), uv.max(0)]


def test_keypoints_bound_the_primitive_as_its_projected_box():
    """The bar and cube of axis a form the box [-15, 105] x [-15, 15]^2 u, whose silhouette
    is the convex hull of its 8 projected corners: 4 cube corners (keypoints 1-8 on the
    -a side) and the 4 tip-face corners (keypoints 10-13)."""
    from matplotlib.path import Path as Polygon

    cfg = _online_cfg()
    crops = OnlineCrops(BUILTIN, "train_pbr", 10, cfg.model_copy(update={"augment": None}), seed=1)
    kp3 = keypoints_3d(1.0)
    checked = 0
    for item in itertools.islice(iter(crops), 12):
        prims, kp = item["primitives"].numpy(), item["keypoints"].numpy()
        S = prims.shape[-1]
        centres = np.stack(np.meshgrid(np.arange(S) + 0.5, np.arange(S) + 0.5), -1).reshape(-1, 2)
        for a in range(3):
            corners = [k for k in range(1, 9) if kp3[a, k, a] < 0] + [10, 11, 12, 13]
            pts = kp[a, corners]
            hull = pts[cv2.convexHull(pts.astype(np.float32), returnPoints=False).ravel()]
            inside = Polygon(hull).contains_points(centres).reshape(S, S)  # pixel (x, y) samples (x + .5, y + .5)
            if inside.sum() < 4:
                continue
            assert_within_one_pixel(inside, prims[a].max(0) > 0.5)
            checked += 1
    assert checked >= 20


def test_the_stream_is_deterministic_and_a_resumed_run_sees_new_crops():
    cfg = _online_cfg()

    def first(start: int):
        return next(iter(OnlineCrops(BUILTIN, "train_pbr", 5, cfg, seed=2, start=start)))

    a, b, c = first(0), first(0), first(1)
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in ("crop", "primitives", "keypoints"))
    assert not np.allclose(a["keypoints"].numpy(), c["keypoints"].numpy())
    assert a["crop"].shape == (3, 64, 64) and a["primitives"].shape == (3, 3, 64, 64)
    assert a["keypoints"].shape == (3, 14, 2)


def test_the_shuffle_buffer_hands_out_the_same_crops_in_a_mixed_order():
    """With a buffer of N crops the stream is a permutation of the in-order stream (each
    item equal to the in-order item of its index), the first M items are among the first
    M + N rendered, and a batch mixes crops rendered far apart (many render calls)."""
    cfg = _online_cfg(**{"data.online.sheets_per_render": 1})

    def stream(size: int, n: int) -> list:
        c = cfg.model_copy(update={"online": cfg.online.model_copy(update={"shuffle": size})})
        return list(itertools.islice(iter(OnlineCrops(BUILTIN, "train_pbr", 10, c, seed=3)), n))

    N, M = 24, 32
    plain, mixed = stream(0, M + N), stream(N, M)
    assert [int(it["index"]) for it in plain] == list(range(M + N))
    index = [int(it["index"]) for it in mixed]
    assert len(set(index)) == M and max(index) < M + N
    for it in mixed:
        ref = plain[int(it["index"])]
        assert all(np.array_equal(it[k].numpy(), ref[k].numpy()) for k in ("crop", "primitives", "keypoints"))
    # a uniform draw from the buffer: the items handed out are not the rendered order, and
    # some crops of the buffer's first fill are still held back after M items
    assert index != sorted(index) and len(set(range(N)) - set(index)) > 0


@pytest.mark.parametrize("symmetry", ["canonical", "raw"])
def test_symmetric_objects_are_rendered_as_their_canonical_representative(symmetry):
    # the hex nut (5) is 6-fold about z: its crops show R, and R is the representative of
    # its class facing the crop's camera; raw rotations are that representative 1 time in 6
    from evaluation.geometry.transforms import axis_angle_to_matrix

    S = axis_angle_to_matrix(np.array([0.0, 0, 1]), np.arange(6) * np.pi / 3)
    items = list(itertools.islice(iter(OnlineCrops(BUILTIN, "train_pbr", 5, _online_cfg(
        **{"data.symmetry": symmetry}), seed=4)), 24))
    R = np.stack([it["R"].numpy() for it in items])
    t = np.stack([it["t"].numpy() for it in items])
    same = np.abs(canonical_rotations(R, S, t) - R).max(axis=(1, 2)) < 1e-9
    assert same.all() if symmetry == "canonical" else same.mean() < 0.6


def test_keypoint_targets_match_the_crop_camera():
    """An online crop's keypoints are the pose's projection through the crop box."""
    cfg = _online_cfg()
    ren = SheetRenderer(bop.model_path(bop.models_dir(BUILTIN), 10), 110.0, cfg.online)
    try:
        sheet = ren.render(np.random.default_rng(0))[-1]
    finally:
        ren.close()
    box = crop_box(sheet.boxes[0], 1.2)
    kp = keypoint_targets(sheet.R[0], sheet.t[0], sheet.K, 110.0, box, 64)
    # by hand: the cube centre (keypoint 0) is the model origin, at t
    u = sheet.K @ sheet.t[0]
    expected = (u[:2] / u[2] - box[:2]) * 64 / box[2]
    assert np.allclose(kp[:, 0], expected)


def test_training_from_the_online_source_and_from_a_mix(crop_set, tmp_path):
    from model.predict import load_pose_nets, predict
    from model.train import load_checkpoint, train

    for source in ("online", "mix"):
        out = tmp_path / f"run-{source}"
        cfg = load_config(TINY, **{"data.source": source, "data.online.epoch_size": 8, "train.batch_size": 4,
                                   "train.max_samples": 4, "train.epochs": 2, "seg.enabled": False,
                                   "train.calibrate": 8 if source == "online" else 0,
                                   "net.sigma_input": "primitives" if source == "online" else "features",
                                   "train.sigma_fit.crops": 8 if source == "online" else 0,
                                   "train.sigma_fit.epochs": 2})
        train(crop_set, "train_pbr", [10], cfg, out, device="cpu")
        log = (out / "obj_000010" / "log.csv").read_text().splitlines()
        assert (out / "obj_000010" / "model.pt").is_file() and len(log) == 1 + cfg.train.epochs
        meta = json.loads((out / "run.json").read_text())
        assert meta["config"]["data"]["source"] == source
    # the sigma head was fit on the frozen network, before the calibration
    fit = json.loads((tmp_path / "run-online" / "obj_000010" / "sigma_fit.json").read_text())
    assert fit["crops"] == 8 and fit["epochs"] == 2
    assert not (tmp_path / "run-mix" / "obj_000010" / "sigma_fit.json").exists()
    state = load_checkpoint(tmp_path / "run-online" / "obj_000010" / "model.pt")["model"]
    assert any(k.startswith("sigma_net.") for k in state) and not any(".log_sigma." in k for k in state)
    # the calibrated threshold is stored with the weights and is predict's default
    cal = json.loads((tmp_path / "run-online" / "obj_000010" / "calibration.json").read_text())
    stored = load_checkpoint(tmp_path / "run-online" / "obj_000010" / "model.pt")["sigma_o"]
    assert cal["n"] == 8 and len(cal["candidates"]) >= 2
    assert len(cal["spearman"]) == 3 and all(r is None or -1.0 <= r <= 1.0 for r in cal["spearman"])
    assert stored == (float("inf") if cal["sigma_o"] is None else cal["sigma_o"])
    assert load_pose_nets(tmp_path / "run-online")[10].sigma_o == stored
    s = predict(crop_set, "train_pbr", tmp_path / "run-online", tmp_path / "p_ds-train_pbr.csv", "gt", device="cpu",
                obj_ids=[10], scene_ids=[0])
    assert s["sigma_o"] == {10: stored}
    assert load_pose_nets(tmp_path / "run-mix")[10].sigma_o is None  # not calibrated: predict uses 0.4
    s = predict(crop_set, "train_pbr", tmp_path / "run-mix", tmp_path / "q_ds-train_pbr.csv", "gt", device="cpu",
                obj_ids=[10], scene_ids=[0])
    assert s["sigma_o"] == {10: 0.4}


def test_bad_input_gives_one_line_naming_the_value(crop_set, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("data: {source: disk}\n")
    with pytest.raises(ConfigError, match="disk"):
        load_config(bad)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(OnlineConfigError, match="has no images"):
        OnlineCrops(crop_set, "train_pbr", 10, _online_cfg(**{"data.online.backgrounds": [str(empty)]}))
    with pytest.raises(KeyError, match="unknown object id 99"):
        OnlineCrops(crop_set, "train_pbr", 99, _online_cfg())
    far = _online_cfg(**{"data.online.distance": [20000.0, 30000.0]})
    with pytest.raises(OnlineConfigError, match="renders nothing"):
        next(iter(OnlineCrops(crop_set, "train_pbr", 10, far)))
    near = _online_cfg(**{"data.online.distance": [30.0, 40.0]})
    with pytest.raises(OnlineConfigError, match="does not fit"):
        next(iter(OnlineCrops(crop_set, "train_pbr", 10, near)))
    alone = tmp_path / "alone"
    (alone / "models").mkdir(parents=True)
    info = json.loads((bop.models_dir(crop_set) / "models_info.json").read_text())
    (alone / "models" / "models_info.json").write_text(json.dumps({"10": info["10"]}))
    (alone / "models" / "obj_000010.ply").write_bytes(bop.model_path(bop.models_dir(crop_set), 10).read_bytes())
    with pytest.raises(OnlineConfigError, match="distractors: .* has no other object than 10"):
        OnlineCrops(alone, "train_pbr", 10, _online_cfg(**{"data.online.distractors": 0.5}))
    # through the command line: one line, exit 2
    cfg = tmp_path / "online-empty.yaml"
    cfg.write_text(TINY.read_text().replace("workers: 0}", f"workers: 0, source: online, "
                                                           f"online: {{backgrounds: [{empty}]}}}}"))
    for args, needle in ((["--config", cfg], "has no images"), (["--config", bad], "disk")):
        r = run("model", "train", "--dataset", crop_set, "--obj-ids", "10", "--no-segnet", "--run", tmp_path / "r",
                *args)
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "r" / "run.json").exists()  # nothing half-written


def _sheets_for(ren: SheetRenderer, cfg, seed: int, n: int) -> list:
    """n sheets of at least 3 instances each (every sheet then draws 3 materials)."""
    rng, sheets = np.random.default_rng(seed), []
    while len(sheets) < n:
        R, t = sheet_poses(rng, cfg, ren.extent, random_rotations(rng, 48))
        if len(R) >= 3:
            sheets.append((R, t, []))
    return sheets


def test_the_sheets_of_one_render_are_each_the_image_of_its_poses_alone():
    """``sheets_per_render: 4``: one pyrender call draws a 2 x 2 grid of sheets, each moved
    to its place by the vertex shader and clipped to it. Each sheet (under the same random
    state) is then the image its poses give when drawn alone, up to one level of rounding,
    even where a neighbour of sheet 0 reaches over its right edge, into sheet 1's place."""
    cfg = _online_cfg(**{"data.online.sheets_per_render": 4}).online
    mdir = bop.models_dir(BUILTIN)
    ren = SheetRenderer(bop.model_path(mdir, 10), 110.0, cfg, distractors=[bop.model_path(mdir, 5)])
    try:
        sheets = _sheets_for(ren, cfg, 4, 4)
        # a hex nut centred on sheet 0's right edge, behind everything: half of it is outside
        z = cfg.distance[1] + 200.0
        t = z * np.linalg.inv(ren.K) @ np.array([cfg.width, cfg.height / 2, 1.0])
        sheets[0] = (*sheets[0][:2], [(0, np.eye(3), t)])
        together = ren.render_sheets(np.random.default_rng(9), sheets)
        for j, sheet in enumerate(sheets):
            alone = ren.render_sheets(np.random.default_rng(9), [sheet])[0]
            assert np.abs(together[j].rgba.astype(int) - alone.rgba.astype(int)).max() <= 1
            assert np.array_equal(together[j].prim_labels, alone.prim_labels)
        edge = together[0].rgba[:, -3:, 3]
        assert (edge > 0).sum() > 20  # the neighbour reaches the edge of sheet 0
    finally:
        ren.close()


def test_the_sheet_shaders_shade_as_pyrenders_own():
    """The edited mesh shaders (the grid placement, no point or spot light loops) against
    pyrender's stock renderer on the same scene: the same colour on every pixel inside
    both silhouettes (their edges differ: pyrender multisamples)."""
    import pyrender

    cfg = _online_cfg(**{"data.online.sheets_per_render": 1, "data.online.supersample": 1}).online
    ren = SheetRenderer(bop.model_path(bop.models_dir(BUILTIN), 10), 110.0, cfg)
    stock = pyrender.OffscreenRenderer(cfg.width, cfg.height)
    try:
        for seed in range(3):
            [(R, t, _)] = _sheets_for(ren, cfg, seed, 1)
            ren._set_scene(np.random.default_rng(seed), [(R, t, [])])
            ren.renderer.draw(ren.scene)
            ours = ren.renderer.read()
            scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=ren.scene.ambient_light)
            for node in ren.scene.nodes:
                if node.camera is not None or node.light is not None:
                    scene.add(node.camera or node.light, pose=ren.scene.get_pose(node))
                elif node.mesh is not None:
                    p = node.mesh.primitives[0]
                    poses = p.poses.copy()
                    poses[:, 3] = [0, 0, 0, 1]  # a plain rigid pose, as pyrender expects
                    scene.add(pyrender.Mesh([pyrender.Primitive(
                        positions=p.positions, normals=p.normals, indices=p.indices, color_0=p.color_0,
                        material=p.material, mode=p.mode, poses=poses)]))
            theirs, _ = stock.render(scene, flags=pyrender.RenderFlags.RGBA)
            # inside both silhouettes, off the faces' edges (where ours is locally flat)
            k = np.ones((3, 3), np.uint8)
            flat = (cv2.dilate(ours[..., :3], k) - cv2.erode(ours[..., :3], k)).max(-1) <= 2
            both = (ours[..., 3] == 255) & (theirs[..., 3] == 255)
            inside = (cv2.erode(both.astype(np.uint8), k) > 0) & flat
            assert inside.sum() > 1000
            diff = np.abs(ours.astype(int) - theirs.astype(int))[inside]
            assert diff.max() <= 1
    finally:
        stock.delete()
        ren.close()
