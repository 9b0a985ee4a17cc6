"""BOP24 6D-detection mAP: hand-made scenes with precision, recall and the 101-point AP
derived by hand, the toolkit's rules (low-visibility GT, duplicates, objects without
targets, the per-image cap), bad input, the targets writers, and GT as estimates on the
real LM-O sample."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from evaluation import bop, bop24
from evaluation.bop import Estimate, GtInfo, GtPose, ImageTarget

EXT = (40.0, 30.0, 20.0)
DIAM = math.sqrt(sum(e * e for e in EXT))  # box diameter, 53.85 mm
K = np.array([[500.0, 0, 160.0], [0, 500.0, 120.0], [0, 0, 1]])
I3 = np.eye(3)
A, B, C = np.array([0.0, 0, 1000]), np.array([300.0, 0, 1000]), np.array([-300.0, 0, 1000])
X, Y = np.array([1.0, 0, 0]), np.array([0.0, 1, 0])


def _info(v: float) -> GtInfo:
    return GtInfo((0, 0, 1, 1), (0, 0, 1, 1), 100, 100, int(100 * v), v)


def _dataset(root: Path, gt: dict[int, list[GtPose]], visib: dict[int, list[float]], width: int = 640,
             scene_id: int = 1) -> Path:
    """Boxes 40 x 30 x 20 mm (objects 1, 2, 3), a 640 x 240 camera (f = 500 px), one scene."""
    box = trimesh.creation.box(extents=EXT)
    info = bop.compute_model_info(box.vertices)
    for o in (1, 2, 3):
        bop.save_model(bop.model_path(root / "models", o), box.vertices, box.faces)
    bop.write_models_info(root / "models" / "models_info.json", {1: info, 2: info, 3: info})
    bop.write_camera_json(root / "camera.json", bop.DatasetCamera(width, 240, K))
    sdir = bop.scene_dir(root, "test", scene_id)
    bop.write_scene_gt(sdir / "scene_gt.json", gt)
    bop.write_scene_camera(sdir / "scene_camera.json", {im: bop.CameraInfo(K, 1.0) for im in gt})
    bop.write_scene_gt_info(sdir / "scene_gt_info.json", {im: [_info(v) for v in vs] for im, vs in visib.items()})
    bop.write_targets_bop24(bop.targets_path(root, "test", protocol="bop24"), [(scene_id, im) for im in gt])
    return root


def _est(im: int, obj: int, score: float, t: np.ndarray) -> Estimate:
    return Estimate(1, im, obj, score, I3, t, 0.2)


def _scene_by_hand(root: Path) -> tuple[Path, list[Estimate]]:
    gt = {0: [GtPose(1, I3, A), GtPose(1, I3, B), GtPose(1, I3, C)],
          1: [GtPose(1, I3, A), GtPose(2, I3, B)]}
    visib = {0: [0.9, 0.8, 0.05], 1: [0.9, 0.05]}
    ests = [
        _est(0, 1, 0.95, C.copy()),               # e_f: on g2, visible 5 %: ignored at every threshold
        _est(0, 1, 0.9, A + 0.12 * DIAM * X),     # e_a: MSSD 0.12 x diameter (6.46 mm) from g0
        _est(0, 1, 0.8, B.copy()),                # e_b: on g1
        _est(0, 1, 0.7, A + 0.02 * DIAM * X),     # e_c: a duplicate of g0, 0.02 x diameter (1.08 mm) away
        _est(1, 1, 0.6, A + 100.0 * Y),           # e_d: far from everything (100 mm > diameter: inf)
        _est(1, 1, 0.5, A.copy()),                # e_e: on g0 of image 1
        _est(1, 2, 0.9, B.copy()),                # object 2: its only GT is visible 5 %: no targets
        _est(1, 2, 0.8, A.copy()),                # ... and a false positive: object 2 is skipped anyway
        _est(1, 3, 0.9, A.copy()),                # object 3 has no GT in image 1: no error, not counted
        _est(5, 1, 0.9, A.copy()),                # image 5 is not a target
    ]
    return _dataset(root, gt, visib), ests


# AP of object 1 by hand. 3 targets: g0, g1 of image 0 and g0 of image 1 (g2 is visible 5 %).
# e_f takes g2 at every threshold and is ignored. Recall thresholds r_k = k / 100.
# Threshold below 0.12 x diameter (MSSD 0.05, 0.10; MSSD_mm 2, 4, 6): e_a matches nothing, e_c gets g0.
#   by score: e_a FP, e_b TP, e_c TP, e_d FP, e_e TP -> recall 0, 1/3, 2/3, 2/3, 1; precision 0, 1/2, 2/3, 1/2, 3/5
#   interpolated: 2/3 for k = 0..66 (r <= 2/3), 3/5 for k = 67..100: AP = (67 * 2/3 + 34 * 3/5) / 101 = 976 / 1515
AP_LOW = 976 / 1515
# Threshold above it (MSSD 0.15 .. 0.50; MSSD_mm 8 .. 20): e_a gets g0, its duplicate e_c is a false positive.
#   e_a TP, e_b TP, e_c FP, e_d FP, e_e TP -> recall 1/3, 2/3, 2/3, 2/3, 1; precision 1, 1, 2/3, 1/2, 3/5
#   interpolated: 1 for k = 0..66, 3/5 for k = 67..100: AP = (67 + 34 * 3/5) / 101 = 437 / 505
AP_HIGH = 437 / 505


def test_map_by_hand(tmp_path):
    ds, ests = _scene_by_hand(tmp_path / "ds")
    s = bop24.evaluate(ds, ests, metrics=["bop24_mssd", "bop25_mm"])
    mssd = (2 * AP_LOW + 8 * AP_HIGH) / 10
    mssd_mm = (3 * AP_LOW + 7 * AP_HIGH) / 10
    # object 2 (no GT visible >= 10 %) is skipped: the mAPs are object 1's
    assert sorted(s.per_object) == [1]
    assert s.scores["bop24_mAP_mssd"] == pytest.approx(mssd, abs=1e-12)
    assert s.scores["bop25_mAP"] == s.scores["bop24_mAP_mssd"]
    assert s.scores["bop24_mAP_mssd_mm"] == pytest.approx(mssd_mm, abs=1e-12)
    assert s.scores["bop25_mAP_mm"] == s.scores["bop24_mAP_mssd_mm"]
    assert "bop24_mAP" not in s.scores and "bop24_mAP_mspd" not in s.scores
    assert s.n_targets == 3 and s.n_estimates == len(ests)
    assert s.scores["bop24_average_time_per_image"] == pytest.approx(0.2)
    text = " ".join(s.warnings)
    assert "1 estimates are for images that are not targets" in text
    assert "1 estimates are of objects with no GT in their image" in text
    assert "objects [2]" in text


def test_the_low_visibility_gt_is_what_makes_the_estimate_ignored(tmp_path):
    """The same scene with g2 visible 50 %: 4 targets, e_f a true positive first in the ranking.
    Low threshold: e_f TP, e_a FP, e_b TP, e_c TP, e_d FP, e_e TP -> recall 1/4, 1/4, 1/2, 3/4, 3/4, 1,
    precision 1, 1/2, 2/3, 3/4, 3/5, 2/3: interpolated 1 (k = 0..25), 3/4 (k = 26..75), 2/3 (k = 76..100).
    High threshold: TP TP TP FP FP TP -> precision 1, 1, 1, 3/4, 3/5, 2/3: 1 (k = 0..75), 2/3 (k = 76..100)."""
    ds, ests = _scene_by_hand(tmp_path / "ds")
    sdir = bop.scene_dir(ds, "test", 1)
    bop.write_scene_gt_info(sdir / "scene_gt_info.json",
                            {0: [_info(0.9), _info(0.8), _info(0.5)], 1: [_info(0.9), _info(0.05)]})
    low = (26 + 50 * 3 / 4 + 25 * 2 / 3) / 101
    high = (76 + 25 * 2 / 3) / 101
    s = bop24.evaluate(ds, ests, metrics=["bop24_mssd"])
    assert s.scores["bop24_mAP_mssd"] == pytest.approx((2 * low + 8 * high) / 10, abs=1e-12)
    assert s.n_targets == 4


def test_duplicates_are_false_positives(tmp_path):
    """Two images with one GT each; image 0 has a second, lower-scored copy of its estimate.
    TP (0.9), FP (0.8), TP (0.7): recall 1/2, 1/2, 1; precision 1, 1/2, 2/3; interpolated 1 for
    k = 0..50, 2/3 for k = 51..100: AP = (51 + 50 * 2/3) / 101 = 253 / 303 at every threshold."""
    ds = _dataset(tmp_path / "ds", {0: [GtPose(1, I3, A)], 1: [GtPose(1, I3, A)]}, {0: [1.0], 1: [1.0]})
    ests = [_est(0, 1, 0.9, A.copy()), _est(0, 1, 0.8, A.copy()), _est(1, 1, 0.7, A.copy())]
    s = bop24.evaluate(ds, ests, metrics=["bop24"])
    for k in ("bop24_mAP_mssd", "bop24_mAP_mssd_mm", "bop24_mAP_mspd", "bop24_mAP", "bop25_mAP", "bop25_mAP_mm"):
        assert s.scores[k] == pytest.approx(253 / 303, abs=1e-12), k
    single = bop24.evaluate(ds, [ests[0], ests[2]], metrics=["bop24"])
    assert single.scores["bop24_mAP"] == 1.0


def test_mspd_is_normalized_by_image_width(tmp_path):
    """A 7 mm sideways shift at z = 1000: the nearest box face (z = 990) moves by 500 * 7 / 990 = 3.54 px.
    At width 320 errors are doubled to 7.07 px: correct for thresholds 10 .. 50 px, AP 1 there and 0 at
    5 px: mAP 0.9 (1.0 at width 640)."""
    gt = {0: [GtPose(1, I3, A)]}
    for width, expected in ((640, 1.0), (320, 0.9)):
        ds = _dataset(tmp_path / f"w{width}", gt, {0: [1.0]}, width=width)
        s = bop24.evaluate(ds, [_est(0, 1, 1.0, A + [7.0, 0, 0])], metrics=["bop24_mspd"])
        assert s.scores["bop24_mAP_mspd"] == pytest.approx(expected, abs=1e-12)


def test_estimates_per_image_are_capped_as_the_toolkit(tmp_path):
    """100 far-off estimates scored above the exact one: the toolkit keeps the 100 best of the
    image, so the exact one is dropped (AP 0). Without the cap it ranks 101st: precision 1/101 at
    recall 1 and 0 before, so every interpolated precision is 1/101."""
    ds = _dataset(tmp_path / "ds", {0: [GtPose(1, I3, A)]}, {0: [1.0]})
    ests = [_est(0, 1, 0.5 + k / 1000, A + 200.0 * Y) for k in range(100)] + [_est(0, 1, 0.1, A.copy())]
    s = bop24.evaluate(ds, ests, metrics=["bop24_mssd"])
    assert s.scores["bop24_mAP_mssd"] == 0.0 and "1 estimates beyond the 100" in " ".join(s.warnings)
    s = bop24.evaluate(ds, ests, metrics=["bop24_mssd"], max_per_image=None)
    assert s.scores["bop24_mAP_mssd"] == pytest.approx(1 / 101, abs=1e-15)


def test_average_precision_and_greedy_matching_by_hand():
    # bop_toolkit score.py's own example: TP flags F T T F T F over 6 targets. Recall 0, 1/6, 1/3, 1/3,
    # 1/2, 1/2; precision 0, 1/2, 2/3, 1/2, 3/5, 1/2. Interpolated: 2/3 (k = 0..33), 3/5 (k = 34..50),
    # 0 (k = 51..100): AP = (34 * 2/3 + 17 * 3/5) / 101 = 493 / 1515.
    tp = np.array([0, 1, 1, 0, 1, 0])
    tp_c, fp_c = np.cumsum(tp), np.cumsum(1 - tp)
    assert bop24.average_precision(tp_c / 6, tp_c / (tp_c + fp_c)) == pytest.approx(493 / 1515, abs=1e-15)
    assert bop24.average_precision(np.array([]), np.array([])) == 0.0
    # greedy, not optimal: the first estimate takes its best GT even if that leaves the second unmatched
    assert bop24.greedy_match(np.array([[0.1, 0.2], [0.15, 1.0]]), 0.3).tolist() == [0, -1]
    assert bop24.greedy_match(np.array([[0.2, 0.1], [0.15, 1.0]]), 0.3).tolist() == [1, 0]
    assert bop24.greedy_match(np.array([[0.1, 0.1], [0.3, 0.3]]), 0.3).tolist() == [0, -1]  # ties: lowest id; strict <
    assert bop24.greedy_match(np.array([[math.inf], [0.2]]), 0.3).tolist() == [-1, 0]


def test_targets_bop24_reader(tmp_path):
    p = tmp_path / "t.json"
    bop.write_targets_bop24(p, [(2, 5), (1, 3), (2, 5)])
    assert json.loads(p.read_text()) == [{"im_id": 3, "scene_id": 1}, {"im_id": 5, "scene_id": 2}]
    assert bop.read_targets_bop24(p) == [ImageTarget(1, 3), ImageTarget(2, 5)]
    # a BOP19 file is read as its images (extra keys ignored, each image once, first-appearance order)
    p.write_text(json.dumps([{"scene_id": 2, "im_id": 9, "obj_id": 1, "inst_count": 1},
                             {"scene_id": 1, "im_id": 0, "obj_id": 1, "inst_count": 2},
                             {"scene_id": 2, "im_id": 9, "obj_id": 5, "inst_count": 1}]))
    assert bop.read_targets_bop24(p) == [ImageTarget(2, 9), ImageTarget(1, 0)]
    with pytest.raises(bop.FormatError, match=r"t.json: field '\[2\].obj_id': unknown object id 5"):
        bop.read_targets_bop24(p, obj_ids=[1])


@pytest.mark.parametrize("content,message", [
    ("[{\"scene_id\": 1, ", r"t.json: malformed JSON"),
    ("{\"scene_id\": 1}", r"t.json: expected a JSON list"),
    ("[{\"scene_id\": 1}]", r"t.json: field '\[0\].im_id': missing"),
    ("[{\"scene_id\": 1, \"im_id\": -2}]", r"t.json: field '\[0\].im_id': must be >= 0"),
    ("[{\"scene_id\": 1, \"im_id\": 9}]", r"scene_gt.json: field '9': target image \(scene 1\) has no ground truth"),
])
def test_bad_targets(tmp_path, content, message):
    ds, ests = _scene_by_hand(tmp_path / "ds")
    (tmp_path / "t.json").write_text(content)
    with pytest.raises(bop.FormatError, match=message):
        bop24.evaluate(ds, ests, targets_file=tmp_path / "t.json")


def test_bad_inputs_name_file_and_field(tmp_path):
    ds, ests = _scene_by_hand(tmp_path / "ds")
    with pytest.raises(bop.FormatError, match=r"results: field 'row 11.obj_id': unknown object id 9"):
        bop24.evaluate(ds, ests + [_est(0, 9, 1.0, A)])
    info_p = bop.scene_dir(ds, "test", 1) / "scene_gt_info.json"
    bop.write_scene_gt_info(info_p, {0: [_info(0.9)], 1: [_info(0.9), _info(0.05)]})
    with pytest.raises(bop.FormatError, match=r"scene_gt_info.json: field '0': expected 3 entries"):
        bop24.evaluate(ds, ests)
    info_p.unlink()
    with pytest.raises(bop.FormatError, match=r"scene_gt_info.json: file not found"):
        bop24.evaluate(ds, ests)


def test_targets_writers_of_datagen_and_slam(tmp_path):
    """``datagen render``/``scan`` (pipeline.write_targets) and ``slam`` (write_simulation) write the
    BOP24 targets (every image) beside the BOP19 ones; GT as estimates then scores 1."""
    from datagen import pipeline

    ds = _dataset(tmp_path / "ds", {0: [GtPose(1, I3, A), GtPose(2, I3, B)], 3: [GtPose(1, I3, C)]},
                  {0: [0.9, 0.05], 3: [0.02]}, scene_id=0)
    bop.targets_path(ds, "test", protocol="bop24").unlink()
    assert pipeline.write_targets(ds, "test") == 1  # BOP19: only object 1 of image 0 is visible >= 10 %
    assert bop.read_targets_bop24(bop.targets_path(ds, "test", protocol="bop24")) == [ImageTarget(0, 0),
                                                                                    ImageTarget(0, 3)]
    gt = [Estimate(0, 0, 1, 1.0, I3, A, 0.1), Estimate(0, 0, 2, 1.0, I3, B, 0.1), Estimate(0, 3, 1, 1.0, I3, C, 0.1)]
    s = bop24.evaluate(ds, gt)
    assert s.scores["bop24_mAP"] == 1.0 and sorted(s.per_object) == [1]

    from slam import simulate as S

    infos = S.synthetic_infos()
    scenes = [S.synthetic_scene(np.random.default_rng(0), 4, 5, S.SimConfig(), infos=infos)]
    S.write_simulation(tmp_path / "sim", scenes, infos)
    ims = bop.read_targets_bop24(bop.targets_path(tmp_path / "sim", "test", protocol="bop24"))
    assert ims == [ImageTarget(1, f.im_id) for f in scenes[0].frames]


# --- the real LM-O sample ---------------------------------------------------------------------


def _lmo_copy(lmo_dev: Path, root: Path) -> Path:
    """lmo-dev with a scene_gt_info.json (lmo-dev has none): visib_fract 0.05 for every 9th GT
    instance (below the 10 % limit), 0.1 (exactly at it) for every 9th + 1, else 0.6; the BOP24
    targets are the images of its test_targets_bop19.json."""
    root.mkdir()
    (root / "models").symlink_to(lmo_dev / "models")
    (root / "camera.json").write_text((lmo_dev / "camera.json").read_text())
    src, dst = bop.scene_dir(lmo_dev, "test", 2), bop.scene_dir(root, "test", 2)
    dst.mkdir(parents=True)
    for f in ("scene_gt.json", "scene_camera.json"):
        (dst / f).write_text((src / f).read_text())
    gt = bop.read_scene_gt(src / "scene_gt.json")
    k = 0
    info = {}
    for im, gs in sorted(gt.items()):
        info[im] = []
        for _ in gs:
            info[im].append(_info(0.05 if k % 9 == 0 else 0.1 if k % 9 == 1 else 0.6))
            k += 1
    bop.write_scene_gt_info(dst / "scene_gt_info.json", info)
    bop.write_targets_bop24(bop.targets_path(root, "test", protocol="bop24"),
                            bop.read_targets_bop24(bop.targets_path(lmo_dev, "test")))
    return root


def test_gt_as_estimates_on_real_lmo(lmo_dev, tmp_path):
    ds = _lmo_copy(lmo_dev, tmp_path / "lmo")
    gt = bop.read_scene_gt(ds / "test" / "000002" / "scene_gt.json")
    n_gt = sum(len(g) for g in gt.values())
    ests = [Estimate(2, im, g.obj_id, 1.0, g.R, g.t, 0.1) for im, gs in gt.items() for g in gs]
    s = bop24.evaluate(ds, ests)
    for k in ("bop24_mAP", "bop24_mAP_mssd", "bop24_mAP_mspd", "bop24_mAP_mssd_mm", "bop25_mAP", "bop25_mAP_mm"):
        assert s.scores[k] == 1.0, k
    assert sorted(s.per_object) == [1, 5, 6, 8, 9, 10, 11, 12]
    assert all(v == 1.0 for d in s.per_object.values() for v in d.values())
    assert s.n_targets == n_gt - len(range(0, n_gt, 9))  # visib 0.05 is below the limit, 0.1 is not


def test_cli_bop24(lmo_dev, tmp_path):
    ds = _lmo_copy(lmo_dev, tmp_path / "lmo")
    gt = bop.read_scene_gt(ds / "test" / "000002" / "scene_gt.json")
    res = tmp_path / "gt_lmo-test.csv"
    bop.write_results(res, [Estimate(2, im, g.obj_id, 1.0, g.R, g.t, 0.1) for im, gs in gt.items() for g in gs])
    exe = str(Path(sys.executable).parent / "evaluate")
    cmd = [exe, "--metric", "bop24", "--dataset", str(ds), "--results", str(res), "--out", str(tmp_path / "ev")]
    r = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    scores = json.loads((tmp_path / "ev" / "scores_bop24.json").read_text())
    for k in ("bop24_mAP", "bop24_mAP_mssd", "bop24_mAP_mspd", "bop24_mAP_mssd_mm", "bop25_mAP", "bop25_mAP_mm"):
        assert scores[k] == 1.0, k
    assert scores["per_object"]["10"]["bop24_mAP_mspd"] == 1.0
    assert sorted(p.parent.name.split("_")[0] for p in (tmp_path / "ev" / "errors").rglob("errors_000002.json")) \
        == ["error=mspd", "error=mssd"]
    r = subprocess.run([exe, "--metric", "bop24,mssd", "--dataset", str(ds), "--results", str(res), "--out",
                        str(tmp_path / "ev2")], check=False, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "COLUMNS": "300"})
    assert r.returncode == 2 and "BOP24 family" in r.stderr
    bop.targets_path(ds, "test", protocol="bop24").write_text("[{\"scene_id\": 2}]")
    r = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "test_targets_bop24.json: field '[0].im_id': missing" in r.stderr
