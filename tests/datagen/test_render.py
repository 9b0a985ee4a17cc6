"""``datagen render`` end to end at tiny scale, with labels checked independently
(ray casting the GT models with trimesh, tests/raycast.py, not the rasterizer that made
them)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from evaluation import bop, bop19
from evaluation.geometry import primitive as P
from tests.cli import BIN, run
from tests.raycast import cast_depth

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "configs" / "datagen" / "tiny.yaml"


def _render(out: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = run("datagen", "render", "--objects", "builtin", "--dataset", out, "--config", TINY, *args)
    if check:
        assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dg") / "ds"
    _render(out, "--scenes", "2", "--split", "test", "--seed", "3")
    return out


def _near_boundary(mask: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Whether each pixel is within 1 px of the mask's boundary."""
    pad = np.pad(mask, 1)
    nb = np.stack([pad[1 + dy:pad.shape[0] - 1 + dy, 1 + dx:pad.shape[1] - 1 + dx]
                   for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    boundary = nb.any(0) & ~nb.all(0)
    return boundary[ys, xs]


def test_layout_and_readers(dataset):
    assert bop.list_splits(dataset) == ["test"] and bop.list_scenes(dataset, "test") == [0, 1]
    cam = bop.read_camera_json(dataset / "camera.json")
    assert (cam.width, cam.height) == (160, 120)
    infos = bop.read_models_info(dataset / "models_eval" / "models_info.json")
    for s in (0, 1):
        sdir = bop.scene_dir(dataset, "test", s)
        gt, cams = bop.read_scene_gt(sdir / "scene_gt.json"), bop.read_scene_camera(sdir / "scene_camera.json")
        info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")
        assert sorted(gt) == sorted(cams) == sorted(info) == [0, 1]
        for im_id, poses in gt.items():
            assert cams[im_id].R_w2c is not None and cams[im_id].depth_scale == 0.1
            assert bop.read_rgb(bop.image_path(sdir, "rgb", im_id)).shape == (120, 160, 3)
            assert bop.read_depth_exr(bop.image_path(sdir, "depth_exr", im_id)).shape == (120, 160)
            visib = [bop.read_mask(bop.image_path(sdir, "mask_visib", im_id, k)) for k in range(len(poses))]
            assert np.sum(visib, axis=0).max() <= 1  # visible masks never overlap
            for k, (g, gi) in enumerate(zip(poses, info[im_id])):
                assert g.obj_id in infos
                assert gi.px_count_visib == visib[k].sum()
                assert gi.visib_fract == pytest.approx(gi.px_count_visib / gi.px_count_all if gi.px_count_all else 0)
                full = bop.read_mask(bop.image_path(sdir, "mask", im_id, k))
                assert not (visib[k] & ~full).any()  # visible part inside the silhouette
    assert bop.read_targets(bop.targets_path(dataset, "test"))


def test_depth_and_masks_against_ray_casting(dataset):
    infos = bop.read_models_info(dataset / "models" / "models_info.json")
    checked = 0
    for s in (0, 1):
        sdir = bop.scene_dir(dataset, "test", s)
        gt, cams = bop.read_scene_gt(sdir / "scene_gt.json"), bop.read_scene_camera(sdir / "scene_camera.json")
        for im_id, poses in gt.items():
            K = cams[im_id].K
            depth = bop.read_depth_exr(bop.image_path(sdir, "depth_exr", im_id))
            for k, g in enumerate(poses):
                model = bop.load_model(bop.model_path(dataset / "models", g.obj_id))
                cam_mesh = trimesh.Trimesh(model.vertices @ g.R.T + g.t, model.faces, process=False)
                z = cast_depth(cam_mesh, K, depth.shape)
                visib = bop.read_mask(bop.image_path(sdir, "mask_visib", im_id, k))
                full = bop.read_mask(bop.image_path(sdir, "mask", im_id, k))
                if visib.sum() < 10:
                    continue
                both = visib & (z > 0)
                assert np.median(np.abs(depth[both] - z[both])) < 0.5  # mm
                ys, xs = np.nonzero(full != (z > 0))  # silhouette = ray-cast coverage up to edge pixels
                assert _near_boundary(full, ys, xs).all()
                assert infos[g.obj_id].diameter > 0
                checked += 1
    assert checked >= 4


def test_primitive_images_against_ray_casting(dataset):
    sdir = bop.scene_dir(dataset, "test", 0)
    gt, cams = bop.read_scene_gt(sdir / "scene_gt.json"), bop.read_scene_camera(sdir / "scene_camera.json")
    infos = bop.read_models_info(dataset / "models" / "models_info.json")
    g, K = gt[0][0], cams[0].K
    boxes = P.boxes(infos[g.obj_id].diameter)
    for a, axis in enumerate("xyz"):
        im = bop.read_primitive(bop.image_path(sdir, f"primitive_{axis}", 0, 0))
        parts = []
        for lo, hi in (boxes[0], boxes[1 + a]):
            b = trimesh.creation.box(bounds=np.stack([lo, hi]))
            parts.append(cast_depth(trimesh.Trimesh(b.vertices @ g.R.T + g.t, b.faces), K, im.shape[:2]))
        cube, bar = parts
        owner = np.where((cube > 0) & ((bar == 0) | (cube <= bar)), 0, np.where(bar > 0, 1, -1))
        colour = np.full(im.shape[:2], -1)
        colour[(im == P.CUBE_COLOR).all(2)] = 0
        colour[(im == P.COLORS[a]).all(2)] = 1
        colours = {tuple(c) for c in np.unique(im.reshape(-1, 3), axis=0).tolist()}
        assert colours <= {(0, 0, 0), tuple(P.CUBE_COLOR.tolist()), tuple(P.COLORS[a].tolist())}  # flat, no shading
        ys, xs = np.nonzero(owner != colour)  # only where a pixel centre is at a part's edge
        pad = np.pad(owner, 1, constant_values=-1)
        nb = np.stack([pad[1 + dy:pad.shape[0] - 1 + dy, 1 + dx:pad.shape[1] - 1 + dx]
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
        assert (nb.min(0) != nb.max(0))[ys, xs].all()
        assert (colour == 1).sum() > 0


def test_gt_as_estimates_scores_one(dataset):
    ests = []
    for s in (0, 1):
        gt = bop.read_scene_gt(bop.scene_dir(dataset, "test", s) / "scene_gt.json")
        ests += [bop.Estimate(s, im, g.obj_id, 1.0, g.R, g.t, 0.1) for im, gs in gt.items() for g in gs]
    scores = bop19.evaluate(dataset, ests, metrics=["bop"])
    assert scores.scores["bop19_average_recall"] == 1.0


def _same_dataset(a: Path, b: Path) -> None:
    """The two dataset folders hold the same files with the same bytes."""
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file()) and len(files) > 20
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_same_seed_same_dataset_and_workers_do_not_matter(tmp_path):
    _render(tmp_path / "a", "--scenes", "2", "--seed", "5")
    _render(tmp_path / "b", "--scenes", "2", "--seed", "5", "--workers", "2")
    _same_dataset(tmp_path / "a", tmp_path / "b")


def test_resume_after_a_kill(tmp_path):
    env = dict(os.environ)
    args = ["--scenes", "3", "--images-per-scene", "4", "--seed", "9"]
    _render(tmp_path / "ref", *args)
    out = tmp_path / "killed"
    proc = subprocess.Popen([str(BIN / "datagen"), "render", "--objects", "builtin", "--dataset", str(out),
                             "--config", str(TINY), *args], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    split = out / "train_pbr"
    deadline = time.time() + 300
    while time.time() < deadline and not ((split / "000000").is_dir() and (split / ".000001.tmp").is_dir()):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (split / "000000").is_dir() and not (split / "000002").exists()
    again = _render(out, *args, check=False)
    assert again.returncode == 2 and "--resume" in again.stderr  # refuses to overwrite silently
    _render(out, *args, "--resume")
    assert not list(split.glob(".*.tmp"))
    _same_dataset(tmp_path / "ref", out)


def test_bad_config_names_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("render: {spp: 0}\n")
    r = run("datagen", "render", "--dataset", tmp_path / "o", "--config", bad, timeout=120)
    assert r.returncode == 2 and "bad.yaml: field 'render.spp'" in r.stderr and r.stderr.count("\n") == 1


def test_scan_sequence_is_consistent_with_the_robot(tmp_path):
    from robot import kinematics as kin

    out = tmp_path / "scan"
    r = run("datagen", "scan", "--dataset", out, "--frames", "12", "--config", TINY, timeout=600)
    assert r.returncode == 0, r.stderr
    sdir = bop.scene_dir(out, "test", 0)
    robot = bop.read_scene_robot(sdir / "scene_robot.json")
    cams = bop.read_scene_camera(sdir / "scene_camera.json")
    info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")
    assert robot.robot == kin.ROBOT_NAME and sorted(robot.frames) == sorted(cams) == list(range(12))
    T_fc = np.eye(4)
    T_fc[:3, :3], T_fc[:3, 3] = robot.R_c2f, robot.t_c2f
    joints = np.array([robot.frames[i].joints for i in range(12)])
    for i in range(12):
        assert kin.within_limits(joints[i])
        T_bc = kin.fk(joints[i]) @ T_fc  # camera in the base (world) frame by forward kinematics
        assert cams[i].R_w2c == pytest.approx(T_bc[:3, :3].T, abs=1e-9)
        assert -cams[i].R_w2c.T @ cams[i].t_w2c == pytest.approx(T_bc[:3, 3], abs=1e-6)
        assert sum(g.px_count_visib > 0 for g in info[i]) >= 1  # the objects stay in view
    assert np.abs(np.diff(joints, axis=0)).max() <= 1.2  # viewpoints at most 1.2 rad apart per joint: no flips


def test_offline_augmentation_keeps_labels(dataset, tmp_path):
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(dataset, ds)
    cmd = ["datagen", "augment", "--dataset", str(ds), "--split", "test",
           "--config", str(REPO / "configs" / "augment" / "paper.yaml"), "--seed", "1"]
    r = run(*cmd, timeout=300)
    assert r.returncode == 0, r.stderr
    assert bop.list_scenes(ds, "test_aug") == [0, 1]
    changed = []
    for s in (0, 1):
        src, dst = bop.scene_dir(ds, "test", s), bop.scene_dir(ds, "test_aug", s)
        for f in src.rglob("*"):
            if f.is_file() and f.parent.name != "rgb":
                assert (dst / f.relative_to(src)).read_bytes() == f.read_bytes()
        for im in (0, 1):
            a, b = bop.read_rgb(bop.image_path(src, "rgb", im)), bop.read_rgb(bop.image_path(dst, "rgb", im))
            assert a.shape == b.shape
            changed.append(not np.array_equal(a, b))
    assert any(changed)  # paper.yaml applies several ops with p >= 0.5
    bad = tmp_path / "bad.yaml"
    bad.write_text("blur: {p: 1.5}\n")
    r = run(*cmd[:-4], "--config", str(bad), "--out-split", "x", timeout=300)
    assert r.returncode == 2 and "bad.yaml" in r.stderr and "blur.p" in r.stderr
