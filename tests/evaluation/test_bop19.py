"""The BOP19 protocol on hand-made scenes (expected recalls derived by hand) and GT as
estimates on the real LM-O sample."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from evaluation import bop, bop19
from evaluation.bop import Estimate, GtInfo, GtPose, Target

EXT = (40.0, 30.0, 20.0)
DIAM = math.sqrt(sum(e * e for e in EXT))  # box diameter
K = np.array([[500.0, 0, 160.0], [0, 500.0, 120.0], [0, 0, 1]])
I3 = np.eye(3)
A, B, C = np.array([0.0, 0, 1000]), np.array([300.0, 0, 1000]), np.array([-300.0, 0, 1000])
X = np.array([1.0, 0, 0])


def _dataset(root: Path, visib_c: float, width: int = 640) -> Path:
    box = trimesh.creation.box(extents=EXT)
    bop.save_model(bop.model_path(root / "models", 1), box.vertices, box.faces)
    bop.save_model(bop.model_path(root / "models", 2), box.vertices, box.faces)
    bop.save_model(bop.model_path(root / "models", 3), box.vertices, box.faces)
    info = bop.compute_model_info(box.vertices)
    bop.write_models_info(root / "models" / "models_info.json", {1: info, 2: info, 3: info})
    bop.write_camera_json(root / "camera.json", bop.DatasetCamera(width, 240, K))
    sdir = bop.scene_dir(root, "test", 1)
    gt = {0: [GtPose(1, I3, A), GtPose(1, I3, B), GtPose(1, I3, C), GtPose(2, I3, A + [0, 200, 0])],
          2: [GtPose(1, I3, A), GtPose(1, I3, B)]}
    bop.write_scene_gt(sdir / "scene_gt.json", gt)
    bop.write_scene_camera(sdir / "scene_camera.json", {0: bop.CameraInfo(K, 1.0), 2: bop.CameraInfo(K, 1.0)})
    vis = {0: [0.9, 0.5, visib_c, 0.8], 2: [0.9, 0.8]}
    bop.write_scene_gt_info(sdir / "scene_gt_info.json", {
        im: [GtInfo((0, 0, 1, 1), (0, 0, 1, 1), 100, 100, int(100 * v), v) for v in vs] for im, vs in vis.items()})
    bop.write_targets(bop.targets_path(root, "test"),
                      [Target(1, 0, 1, 2), Target(1, 0, 2, 1), Target(1, 2, 1, 2)])
    return root


def _ests() -> list[Estimate]:
    e = lambda im, obj, s, t: Estimate(1, im, obj, s, I3, t, 0.2)  # noqa: E731
    return [
        e(0, 1, 0.9, A + 0.12 * DIAM * X),  # e1: near g0 (A), normalized MSSD 0.12
        e(0, 1, 0.85, C.copy()),             # e0: exactly on g2 (C)
        e(0, 1, 0.8, A + 0.02 * DIAM * X),   # e2: duplicate near g0, beyond the top-2
        e(0, 1, 0.7, B.copy()),              # e3: exactly on g1, beyond the top-2
        e(0, 3, 0.9, A.copy()),              # extra: object 3 is not a target here
        e(2, 1, 0.9, A + 0.12 * DIAM * X),   # f1
        e(2, 1, 0.8, A + 0.02 * DIAM * X),   # f2: duplicate, gets g0 only when f1 fails
        e(7, 1, 0.9, A.copy()),              # image 7 is not in the dataset
        # no estimate of object 2 in image 0: a missing one
    ]


@pytest.mark.parametrize("visib_c,expected_obj1", [(0.05, (8 + 10) / 40), (0.95, (18 + 10) / 40)])
def test_protocol_by_hand(tmp_path, visib_c, expected_obj1):
    """Thresholds 0.05..0.50 x diameter, top inst_count estimates, most visible GT valid.

    C hidden (visib 0.05): valid GT of image 0 are g0, g1; top-2 = e1, e0; e1 matches
    g0 for the 8 thresholds above 0.12, e0 matches no valid GT: 8 of 20. C visible
    (0.95): valid g0, g2; e0 matches g2 at all 10 thresholds: 18 of 20. Image 2: f1
    takes g0 above 0.12 (8 thresholds), f2 takes it at 0.05 and 0.10: 10 of 20.
    Object 2 has no estimate: 0 of 10."""
    ds = _dataset(tmp_path / "ds", visib_c)
    s = bop19.evaluate(ds, _ests(), metrics=["mssd"])
    assert s.n_targets == 2 + 1 + 2
    assert s.per_object[1]["bop19_average_recall_mssd"] == pytest.approx(expected_obj1)
    assert s.per_object[2]["bop19_average_recall_mssd"] == 0.0
    assert s.scores["bop19_average_recall_mssd"] == pytest.approx((expected_obj1 * 40) / 50)
    assert s.per_scene[1]["bop19_average_recall_mssd"] == s.scores["bop19_average_recall_mssd"]
    assert any("2 estimates" in w and "ignored" in w for w in s.warnings)


def test_mspd_is_normalized_by_image_width(tmp_path):
    # a 7 mm sideways shift at z = 1000: the nearest box face (z = 990) moves by 500 * 7 / 990 px;
    # at width 320 errors are doubled to 7.07 px: correct for thresholds 10..50 = 9 of 10
    ds = _dataset(tmp_path / "ds", 0.05, width=320)
    bop.write_targets(bop.targets_path(ds, "test"), [Target(1, 2, 1, 1)])
    s = bop19.evaluate(ds, [Estimate(1, 2, 1, 1.0, I3, A + [7.0, 0, 0], 0.1)], metrics=["mspd"])
    assert s.scores["bop19_average_recall_mspd"] == pytest.approx(0.9)


def test_unknown_object_in_results_is_an_error(tmp_path):
    ds = _dataset(tmp_path / "ds", 0.05)
    with pytest.raises(bop.FormatError, match="unknown object id 9"):
        bop19.evaluate(ds, [Estimate(1, 0, 9, 1.0, I3, A, 0.1)], metrics=["mssd"])


def test_gt_as_estimates_on_real_lmo(lmo_dev):
    gt = bop.read_scene_gt(lmo_dev / "test" / "000002" / "scene_gt.json")
    ests = [Estimate(2, im, g.obj_id, 1.0, g.R, g.t, 0.1) for im, gs in gt.items() for g in gs]
    s = bop19.evaluate(lmo_dev, ests, metrics=["mssd", "mspd", "add", "auc"])
    assert s.n_targets == 144
    assert s.scores["bop19_average_recall_mssd"] == 1.0 and s.scores["bop19_average_recall_mspd"] == 1.0
    assert s.scores["add_s_accuracy_0.1d"] == 1.0 and s.scores["auc_adds"] == pytest.approx(1.0)


def test_vsd_on_the_real_depth_image(lmo_dev, tmp_path):
    """Image 3 has real depth: GT poses give VSD recall 1; a 10 mm push along z does not."""
    gt = bop.read_scene_gt(lmo_dev / "test" / "000002" / "scene_gt.json")
    targets = [t for t in bop.read_targets(bop.targets_path(lmo_dev, "test")) if t.im_id == 3]
    bop.write_targets(tmp_path / "t.json", targets)
    ests = [Estimate(2, 3, g.obj_id, 1.0, g.R, g.t, 0.1) for g in gt[3]]
    s = bop19.evaluate(lmo_dev, ests, metrics=["bop"], targets_file=tmp_path / "t.json")
    assert s.scores["bop19_average_recall_vsd"] == 1.0 and s.scores["bop19_average_recall"] == 1.0
    far = [Estimate(2, 3, g.obj_id, 1.0, g.R, g.t + [0, 0, 0.3 * 200], 0.1) for g in gt[3]]
    s2 = bop19.evaluate(lmo_dev, far, metrics=["vsd"], targets_file=tmp_path / "t.json")
    assert s2.scores["bop19_average_recall_vsd"] < 0.9


def test_cli_writes_scores_and_resumes(lmo_dev, tmp_path):
    gt = bop.read_scene_gt(lmo_dev / "test" / "000002" / "scene_gt.json")
    res = tmp_path / "gt_lmo-test.csv"
    bop.write_results(res, [Estimate(2, im, g.obj_id, 1.0, g.R, g.t, 0.1) for im, gs in gt.items() for g in gs])
    cmd = [str(Path(sys.executable).parent / "evaluate"), "--metric", "mssd,mspd", "--dataset", str(lmo_dev),
           "--results", str(res), "--out", str(tmp_path / "eval")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    scores = json.loads((tmp_path / "eval" / "scores.json").read_text())
    assert scores["bop19_average_recall_mssd"] == 1.0 and scores["per_object"]["10"]["bop19_average_recall_mspd"] == 1.0
    caches = sorted((tmp_path / "eval" / "errors").rglob("errors_000002.json"))
    assert len(caches) == 2
    # a second run reuses the caches: poison one and the score follows it
    recs = json.loads(caches[0].read_text())
    for rec in recs:
        rec["errors"] = {k: [1e9] for k in rec["errors"]}
    caches[0].write_text(json.dumps(recs))
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0
    again = json.loads((tmp_path / "eval" / "scores.json").read_text())
    poisoned = "mssd" if "mssd" in caches[0].parent.name else "mspd"
    assert again[f"bop19_average_recall_{poisoned}"] == 0.0


def test_error_caches_are_not_reused_for_other_targets(lmo_dev, tmp_path):
    """One cache folder, two target sets: errors cached for one image's targets must not
    stand in for another set's (the key covers the targets, the dataset and the split)."""
    gt = bop.read_scene_gt(lmo_dev / "test" / "000002" / "scene_gt.json")
    ims = sorted(gt)[:2]
    ests = [Estimate(2, im, g.obj_id, 1.0, g.R, g.t, 0.1) for im in ims for g in gt[im]]
    one = [bop.Target(2, ims[0], g.obj_id, 1) for g in gt[ims[0]]]
    both = one + [bop.Target(2, ims[1], g.obj_id, 1) for g in gt[ims[1]]]
    bop.write_targets(tmp_path / "one.json", one)
    bop.write_targets(tmp_path / "both.json", both)
    cache = tmp_path / "errors"
    a = bop19.evaluate(lmo_dev, ests, metrics=["mssd"], targets_file=tmp_path / "one.json", cache_dir=cache)
    b = bop19.evaluate(lmo_dev, ests, metrics=["mssd"], targets_file=tmp_path / "both.json", cache_dir=cache)
    # the exact GT poses are correct for every target of either set
    assert a.scores["bop19_average_recall_mssd"] == 1.0 and b.scores["bop19_average_recall_mssd"] == 1.0


def test_cli_bad_results(lmo_dev, tmp_path):
    res = tmp_path / "x_lmo-test.csv"
    res.write_text("scene,im,obj\n2,3,1\n")
    r = subprocess.run([str(Path(sys.executable).parent / "evaluate"), "--metric", "mssd", "--dataset",
                        str(lmo_dev), "--results", str(res), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "x_lmo-test.csv: field 'line 1'" in r.stderr
    assert not (tmp_path / "o" / "scores.json").exists()


def _two_scenes(tmp_path: Path) -> tuple[Path, list[Estimate]]:
    ds = _dataset(tmp_path / "ds", 0.05)
    import shutil

    shutil.copytree(bop.scene_dir(ds, "test", 1), bop.scene_dir(ds, "test", 2))
    ts = bop.read_targets(bop.targets_path(ds, "test"))
    bop.write_targets(bop.targets_path(ds, "test"), ts + [Target(2, t.im_id, t.obj_id, t.inst_count) for t in ts])
    ests = _ests()
    ests += [Estimate(2, e.im_id, e.obj_id, e.score, e.R, e.t + [1.0, 0, 0], e.time) for e in ests]
    return ds, ests


def test_processes_give_the_same_scores(tmp_path):
    ds, ests = _two_scenes(tmp_path)
    one = bop19.evaluate(ds, ests, metrics=["mssd", "mspd", "add"], workers=1)
    two = bop19.evaluate(ds, ests, metrics=["mssd", "mspd", "add"], workers=2)
    assert one.scores == two.scores and one.per_scene == two.per_scene and len(one.per_scene) == 2


def test_dask_scheduler_gives_the_same_scores(tmp_path):
    from distributed import LocalCluster

    ds, ests = _two_scenes(tmp_path)
    local = bop19.evaluate(ds, ests, metrics=["mssd"])
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        remote = bop19.evaluate(ds, ests, metrics=["mssd"], scheduler=cluster.scheduler_address)
    assert remote.scores == local.scores and remote.per_object == local.per_object


def test_error_caches_keep_infinite_errors(tmp_path):
    """MSSD is inf between far-apart poses (the diameter shortcut): the caches store it
    and a resumed evaluation gives the same scores."""
    ds = _dataset(tmp_path / "ds", 0.05)
    first = bop19.evaluate(ds, _ests(), metrics=["mssd", "add"], cache_dir=tmp_path / "cache")
    cached = sorted((tmp_path / "cache").rglob("errors_000001.json"))
    assert cached and "null" in cached[0].read_text()
    again = bop19.evaluate(ds, _ests(), metrics=["mssd", "add"], cache_dir=tmp_path / "cache")
    assert again.scores == first.scores and again.per_object == first.per_object
