"""COCO bbox / segm AP of BOP22 detections (evaluation.coco), against values derived by
hand from the COCOeval definition:

- IoU thresholds 0.50:0.05:0.95; a detection matches a GT when IoU >= threshold.
- Per threshold, precision is made monotone (p[i] = max(p[i:])) and read at the 101
  recall points 0, 0.01, .., 1 at the first detection whose recall reaches the point
  (0 past the last recall); AP is the mean of those 101 values, then over thresholds.
- Hence: one GT, one detection of IoU u -> AP = (number of thresholds <= u) / 10. A false
  positive ranked before the only true positive -> precision 1/2 at recall 1 -> AP 1/2.
  Recall 1/2 reached at precision 1/2 -> 51 of 101 points (0 .. 0.50) at 1/2 -> AP 25.5/101.
"""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from evaluation import bop, coco
from evaluation.bop.validate import FormatError
from evaluation.gt_results import gt_detections
from tests.cli import run

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "configs" / "datagen" / "tiny.yaml"
W, H = 200, 150  # hand-made images, px
# pycocotools 2.0.11 mask.decode under numpy 2 (the tests decode masks; evaluation.coco does not)
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation:DeprecationWarning")


# ----------------------------------------------------------------------------- helpers


def _rect(x: int, y: int, w: int, h: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y:y + h, x:x + w] = True
    return m


def _runs(mask: np.ndarray) -> dict:
    """Uncompressed COCO RLE written out here (column-major runs, zeros first)."""
    flat = mask.ravel(order="F").astype(int)
    counts, cur, n = [], 0, 0
    for v in flat:
        if v != cur:
            counts.append(n)
            cur, n = v, 0
        n += 1
    counts.append(n)
    return {"size": [int(mask.shape[0]), int(mask.shape[1])], "counts": counts}


def _compressed(mask: np.ndarray) -> dict:
    r = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": list(r["size"]), "counts": r["counts"].decode()}


def _gt(im_id: int, box: tuple[int, int, int, int], obj_id: int = 1, mask: np.ndarray | None = None,
        ignore: bool = False) -> dict:
    m = _rect(*box) if mask is None else mask
    return {"image_id": im_id, "category_id": obj_id, "bbox": list(box), "segmentation": _runs(m),
            "area": int(m.sum()), "iscrowd": 0, "ignore": ignore}


def _det(scene_id: int, im_id: int, box: tuple[int, int, int, int], score: float, obj_id: int = 1,
         mask: np.ndarray | None = None, time: float = -1.0) -> dict:
    m = _rect(*box) if mask is None else mask
    return {"scene_id": scene_id, "image_id": im_id, "category_id": obj_id, "score": score, "bbox": list(box),
            "segmentation": _compressed(m), "time": time}


def _dataset(root: Path, scenes: dict[int, tuple[list[int], list[dict]]], targets: list[tuple[int, int]],
             modal: dict[int, list[dict]] | None = None, info: dict | None = None) -> Path:
    """DATASET/test/SCENE/{scene_camera, scene_gt_coco[_modal]}.json and the targets."""
    for s, (ims, anns) in scenes.items():
        sdir = root / "test" / f"{s:06d}"
        bop.write_scene_camera(sdir / "scene_camera.json", {i: bop.CameraInfo(K=np.eye(3)) for i in ims})
        content = {"info": info or {"description": "hand-made"},
                   "categories": [{"id": i, "name": str(i)} for i in (1, 2)],
                   "images": [{"id": i, "width": W, "height": H} for i in ims],
                   "annotations": [{**a, "id": k + 1} for k, a in enumerate(anns)]}
        bop.write_json(sdir / "scene_gt_coco.json", content)
        if modal and s in modal:
            bop.write_json(sdir / "scene_gt_coco_modal.json", {**content, "annotations": modal[s]})
    bop.write_targets(bop.targets_path(root, "test"), [bop.Target(s, i, 1, 1) for s, i in targets])
    return root


def _results(path: Path, records: list) -> Path:
    path.write_text(json.dumps(records))
    return path


def _score(tmp_path, scenes, targets, dets, iou_type="bbox", bbox="amodal", modal=None) -> coco.CocoScores:
    ds = _dataset(tmp_path / "ds", scenes, targets, modal)
    return coco.evaluate(ds, _results(tmp_path / "res.json", dets), "test", iou_type, bbox)


# ----------------------------------------------------------------------------- (1) real datagen split


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("coco") / "ds"
    r = run("datagen", "render", "--objects", "builtin", "--dataset", out, "--config", TINY, "--scenes", "2",
            "--split", "test", "--seed", "3")
    assert r.returncode == 0, r.stderr
    return out


def _box(mask: np.ndarray) -> list[float]:
    ys, xs = np.nonzero(mask)
    return [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]


def test_datagen_coco_gt_matches_the_mask_images(rendered):
    """scene_gt_coco.json as bop_toolkit's calc_gt_coco.py: amodal box = box of mask/,
    segmentation = mask_visib/, visible box = box of mask_visib/ (all from the PNGs)."""
    n = 0
    for s in bop.list_scenes(rendered, "test"):
        sdir = bop.scene_dir(rendered, "test", s)
        data = json.loads((sdir / "scene_gt_coco.json").read_text())
        assert data["info"]["version"] == "2" and min(a["id"] for a in data["annotations"]) == 1
        amodal = coco.load_scene_coco(rendered, "test", s, "bbox", "amodal").annotations
        visible = coco.load_scene_coco(rendered, "test", s, "bbox", "visible").annotations
        gt = bop.read_scene_gt(sdir / "scene_gt.json")
        k = 0
        for im_id, poses in sorted(gt.items()):
            for gt_id, g in enumerate(poses):
                vis = bop.read_mask(bop.image_path(sdir, "mask_visib", im_id, gt_id))
                if not vis.any():
                    continue
                full = bop.read_mask(bop.image_path(sdir, "mask", im_id, gt_id))
                a, v = amodal[k], visible[k]
                assert (a["image_id"], a["category_id"], a["area"]) == (im_id, g.obj_id, vis.sum())
                assert a["bbox"] == _box(full) and v["bbox"] == _box(vis)
                assert (mask_utils.decode(coco._pyrle(a["segmentation"])) == vis).all()
                k += 1
        assert k == len(amodal)
        n += k
    assert n >= 8


def test_gt_as_results_scores_one(rendered, tmp_path):
    tim = {(t.scene_id, t.im_id) for t in bop.read_targets(bop.targets_path(rendered, "test"))}
    gt = [(s, a) for s in bop.list_scenes(rendered, "test") for a in coco.load_scene_coco(rendered, "test", s).annotations
          if (s, a["image_id"]) in tim]
    assert len({s for s, _ in gt}) == 2
    for bbox in coco.BBOX_TYPES:
        res = tmp_path / f"gt-{bbox}_tiny-test.json"
        r = subprocess.run([sys.executable, "-m", "evaluation.gt_results", "--dataset", str(rendered), "--split",
                            "test", "--coco", "--bbox", bbox, "--out", str(res)], capture_output=True, text=True,
                           timeout=120, check=False)
        assert r.returncode == 0, r.stderr
        assert len(coco.read_detections(res)) == len(gt) == len(gt_detections(rendered, "test", bbox))
        for iou_type in coco.IOU_TYPES:
            sc = coco.evaluate(rendered, res, "test", iou_type, bbox)
            for key in ("AP", "AP50", "AP75", "AR10", "AR100"):
                assert sc.scores[key] == 1.0, (bbox, iou_type, key)
            for key in ("AP_small", "AP_medium", "AP_large"):
                assert sc.scores[key] in (1.0, -1.0)  # -1: no GT of that size
            assert sc.per_object and all(d["AP"] == 1.0 for d in sc.per_object.values())
            assert (sc.n_images, sc.n_gt, sc.n_detections) == (len(tim), len(gt), len(gt))
            assert sc.scores["average_time_per_image"] == -1.0 and not sc.warnings
            if not any(a["ignore"] for _, a in gt):
                # AR1 keeps one detection per image and object: recall = images / instances, per object
                where: dict[int, list[tuple[int, int]]] = {}
                for s, a in gt:
                    where.setdefault(a["category_id"], []).append((s, a["image_id"]))
                assert sc.scores["AR1"] == pytest.approx(np.mean([len(set(v)) / len(v) for v in where.values()]))
            out = coco.write_scores(tmp_path / "eval", sc)
            assert out.name == coco.scores_name(iou_type, bbox)
            written = json.loads(out.read_text())
            assert set(coco.SCORE_KEYS) | {"average_time_per_image", "per_object"} <= set(written)


# ----------------------------------------------------------------------------- (2) hand-derived AP


@pytest.mark.parametrize("iou_type", coco.IOU_TYPES)
def test_one_detection_of_iou_072_passes_half_the_thresholds(tmp_path, iou_type):
    # GT 100 x 100 px; detection = its top 72 rows: IoU 7200 / 10000 = 0.72 for box and mask.
    # Thresholds 0.50 .. 0.70 (5 of 10) match -> AP 1 there, 0 at 0.75 .. 0.95.
    sc = _score(tmp_path, {0: ([0], [_gt(0, (0, 0, 100, 100))])}, [(0, 0)],
                [_det(0, 0, (0, 0, 100, 72), 0.8)], iou_type)
    assert sc.scores["AP"] == pytest.approx(0.5)
    assert sc.scores["AP50"] == pytest.approx(1.0) and sc.scores["AP75"] == pytest.approx(0.0)
    assert sc.scores["AR100"] == pytest.approx(0.5) and sc.scores["AR1"] == pytest.approx(0.5)
    assert sc.scores["AP_large"] == pytest.approx(0.5)  # GT area 10000 > 96^2
    assert sc.scores["AP_small"] == -1.0 and sc.scores["AP_medium"] == -1.0  # no GT there
    assert sc.per_object == {1: pytest.approx({"AP": 0.5, "AP50": 1.0, "AP75": 0.0, "AR100": 0.5})}


@pytest.mark.parametrize("iou_type", coco.IOU_TYPES)
def test_a_false_positive_ranked_first_halves_the_precision(tmp_path, iou_type):
    scenes = {0: ([0], [_gt(0, (0, 0, 100, 100))])}
    fp, tp = (100, 0, 100, 100), (0, 0, 100, 100)  # fp does not overlap the GT
    sc = _score(tmp_path, scenes, [(0, 0)], [_det(0, 0, fp, 0.9), _det(0, 0, tp, 0.5)], iou_type)
    # every threshold: recall 0 then 1 at precision 1/2 -> 101 points at 1/2
    assert sc.scores["AP"] == pytest.approx(0.5) and sc.scores["AP50"] == pytest.approx(0.5)
    assert sc.scores["AR100"] == pytest.approx(1.0)
    assert sc.scores["AR1"] == pytest.approx(0.0)  # one detection per image: only the false positive
    sc = _score(tmp_path / "b", scenes, [(0, 0)], [_det(0, 0, fp, 0.5), _det(0, 0, tp, 0.9)], iou_type)
    assert sc.scores["AP"] == pytest.approx(1.0) and sc.scores["AR1"] == pytest.approx(1.0)


@pytest.mark.parametrize("iou_type", coco.IOU_TYPES)
def test_ignore_regions_as_the_toolkit_fork(tmp_path, iou_type):
    # GT1 normal; GT2, GT3 "ignore" (visib_fract < 0.1). Detections: on GT2 (score 0.9),
    # on GT1 (0.5), none on GT3. Fork: the GT2 detection is neither TP nor FP, GT3 no miss
    # -> AP 1. (Original pycocotools ignores the flag: 3 GT, 2 TP -> 67/101; dropping the
    # ignore regions instead would make the first detection a false positive -> 1/2.)
    anns = [_gt(0, (0, 0, 100, 100)), _gt(0, (100, 0, 100, 100), ignore=True),
            _gt(0, (100, 100, 100, 50), ignore=True)]
    dets = [_det(0, 0, (100, 0, 100, 100), 0.9), _det(0, 0, (0, 0, 100, 100), 0.5)]
    sc = _score(tmp_path, {0: ([0], anns)}, [(0, 0)], dets, iou_type)
    assert sc.scores["AP"] == pytest.approx(1.0) and sc.scores["AR100"] == pytest.approx(1.0)
    assert sc.n_gt == 3


@pytest.mark.parametrize("iou_type", coco.IOU_TYPES)
def test_scenes_merge_without_image_id_collisions(tmp_path, iou_type):
    # Both scenes have image 0. Scene 0: GT at A, no detection. Scene 1: GT at B; detections
    # at A (0.9, a false positive: A is scene 0's) and at B (0.5). Recall 1/2 at precision
    # 1/2 -> AP 25.5/101 (merged into one image it would be 1).
    A, B = (0, 0, 100, 100), (100, 0, 100, 100)
    scenes = {0: ([0], [_gt(0, A)]), 1: ([0], [_gt(0, B)])}
    sc = _score(tmp_path, scenes, [(0, 0), (1, 0)], [_det(1, 0, A, 0.9), _det(1, 0, B, 0.5)], iou_type)
    assert sc.scores["AP"] == pytest.approx(25.5 / 101)
    assert sc.scores["AR100"] == pytest.approx(0.5) and sc.n_images == 2


def test_only_target_images_are_scored_and_time_is_averaged_per_image(tmp_path):
    # Image 1 exists (scene_camera.json) but is not a target: its GT and its (false positive)
    # detection are left out -> AP 1. Times: 0.25 s and 0.75 s per image -> 0.5.
    A, B = (0, 0, 100, 100), (100, 0, 100, 100)
    scenes = {0: ([0, 1], [_gt(0, A), _gt(1, A)])}
    sc = _score(tmp_path, scenes, [(0, 0)], [_det(0, 0, A, 0.5, time=0.25), _det(0, 1, B, 0.9, time=0.75)])
    assert sc.scores["AP"] == pytest.approx(1.0) and sc.n_images == 1 and sc.n_gt == 1 and sc.n_detections == 1
    assert sc.scores["average_time_per_image"] == pytest.approx(0.5)
    assert sc.warnings == ["1 detections are in images that are not targets: left out"]
    # without a targets file every image is scored: image 1 adds a miss and a false positive
    # ranked first -> recall 0 then 1/2 at precision 1/2 -> AP 25.5/101
    bop.targets_path(tmp_path / "ds", "test").unlink()
    sc = coco.evaluate(tmp_path / "ds", tmp_path / "res.json")
    assert sc.scores["AP"] == pytest.approx(25.5 / 101) and sc.n_images == 2
    assert sc.warnings == ["no test_targets_bop19.json: every image of split test is scored"]


def test_amodal_and_visible_boxes(tmp_path):
    # GT: amodal box 100 x 100, visible part (segmentation) its top 52 rows. Detection: the
    # visible part. Amodal IoU 0.52 -> only threshold 0.50 -> AP 0.1; visible IoU 1 -> AP 1;
    # segm IoU 1 -> AP 1. With a scene_gt_coco_modal.json whose box is the top 60 rows it is
    # used instead: IoU 52/60 = 0.867 -> thresholds 0.50 .. 0.85 (8) -> AP 0.8.
    vis = _rect(0, 0, 100, 52)
    scenes = {0: ([0], [_gt(0, (0, 0, 100, 100), mask=vis)])}
    dets = [_det(0, 0, (0, 0, 100, 52), 0.7, mask=vis)]
    assert _score(tmp_path / "a", scenes, [(0, 0)], dets).scores["AP"] == pytest.approx(0.1)
    assert _score(tmp_path / "v", scenes, [(0, 0)], dets, bbox="visible").scores["AP"] == pytest.approx(1.0)
    assert _score(tmp_path / "s", scenes, [(0, 0)], dets, "segm").scores["AP"] == pytest.approx(1.0)
    modal = {0: [{**_gt(0, (0, 0, 100, 60), mask=vis), "id": 1}]}
    sc = _score(tmp_path / "m", scenes, [(0, 0)], dets, bbox="visible", modal=modal)
    assert sc.scores["AP"] == pytest.approx(0.8)
    assert coco.scores_name("bbox", "visible") == "scores_coco_bbox_visible.json"


def test_bbox_ap_uses_boxes_and_segm_ap_masks(tmp_path):
    # detection box = the GT box (IoU 1), detection mask = its top 72 rows (IoU 0.72)
    scenes = {0: ([0], [_gt(0, (0, 0, 100, 100))])}
    dets = [_det(0, 0, (0, 0, 100, 100), 0.6, mask=_rect(0, 0, 100, 72))]
    assert _score(tmp_path / "b", scenes, [(0, 0)], dets, "bbox").scores["AP"] == pytest.approx(1.0)
    assert _score(tmp_path / "s", scenes, [(0, 0)], dets, "segm").scores["AP"] == pytest.approx(0.5)


def test_detection_writer_round_trip_and_empty_results(tmp_path):
    m = _rect(10, 20, 30, 40)
    d = coco.detection_from_mask(0, 0, 1, 0.9, m, time=0.1)
    assert d.bbox == (10.0, 20.0, 30.0, 40.0)  # the mask's box, COCO convention
    coco.write_detections(tmp_path / "r.json", [d])
    back = coco.read_detections(tmp_path / "r.json")
    assert back == [d]
    assert (mask_utils.decode(coco._pyrle(back[0].segmentation)).astype(bool) == m).all()
    scenes = {0: ([0], [_gt(0, (10, 20, 30, 40))])}
    sc = _score(tmp_path, scenes, [(0, 0)], [d.to_json()], "segm")
    assert sc.scores["AP"] == pytest.approx(1.0) and sc.scores["average_time_per_image"] == pytest.approx(0.1)
    gz = tmp_path / "r.json.gz"
    gz.write_bytes(gzip.compress((tmp_path / "r.json").read_bytes()))
    assert coco.read_detections(gz) == [d]
    sc = _score(tmp_path / "e", scenes, [(0, 0)], [])  # no detections: AP 0, not an error
    assert sc.scores["AP"] == 0.0 and sc.scores["AR100"] == 0.0


def test_compressed_rle_runs_agree_with_pycocotools():
    rng = np.random.default_rng(1)
    for _ in range(50):
        h, w = rng.integers(1, 40, 2)
        m = rng.random((h, w)) < rng.random()
        runs = coco.rle_counts(_compressed(m)["counts"], Path("x"), "counts")
        assert runs == _runs(m)["counts"]


# ----------------------------------------------------------------------------- (3) one-line errors


def _err(tmp_path, records_or_text, iou_type="bbox", scenes=None) -> str:
    ds = _dataset(tmp_path / "ds", scenes or {0: ([0], [_gt(0, (0, 0, 100, 100))])}, [(0, 0)])
    res = tmp_path / "res.json"
    res.write_text(records_or_text if isinstance(records_or_text, str) else json.dumps(records_or_text))
    with pytest.raises(FormatError) as e:
        coco.evaluate(ds, res, "test", iou_type)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


GOOD = {"scene_id": 0, "image_id": 0, "category_id": 1, "score": 0.5, "bbox": [0, 0, 10, 10],
        "segmentation": _compressed(_rect(0, 0, 10, 10)), "time": 0.1}


@pytest.mark.parametrize(("record", "iou_type", "expected"), [
    ("[{", "bbox", "res.json: malformed JSON at line 1"),
    ('{"a": 1}', "bbox", "res.json: expected a JSON list of detections"),
    ([{k: v for k, v in GOOD.items() if k != "score"}], "bbox", "res.json: field '[0].score': missing"),
    ([{**GOOD, "image_id": "0"}], "bbox", "field '[0].image_id': expected an integer"),
    ([{**GOOD, "bbox": [0, 0, 10]}], "bbox", "field '[0].bbox': expected [x, y, w, h]"),
    ([{**GOOD, "bbox": [0, 0, -1, 10]}], "bbox", "field '[0].bbox': negative width"),
    ([{**GOOD, "segmentation": {"size": [H, W], "counts": [5, 6]}}], "segm",
     f"field '[0].segmentation.counts': runs sum to 11 px, not h * w = {H * W}"),
    ([{**GOOD, "segmentation": {"size": [H, W], "counts": "!!"}}], "segm",
     "field '[0].segmentation.counts': not a COCO RLE string"),
    ([{**GOOD, "segmentation": {"size": [H, W], "counts": "P"}}], "segm", "ends inside a run"),
    ([{**GOOD, "segmentation": {"counts": "P"}}], "segm", "field '[0].segmentation.size': missing"),
    ([{**GOOD, "segmentation": _runs(np.zeros((10, 10), bool))}], "segm",
     f"field '[0].segmentation.size': mask is 10x10 px (h x w), image 0 of scene 0 is {H}x{W}"),
    ([{**GOOD, "category_id": 9}], "bbox", "field '[0].category_id': unknown category id 9"),
    ([{**GOOD, "image_id": 7}], "bbox", "field '[0].image_id': image 7 is not in scene 0"),
    ([{**GOOD, "scene_id": 5}], "bbox", "field '[0].scene_id': scene 5 is not in"),
    ([GOOD, {**GOOD, "time": 0.3}], "bbox", "field '[1].time': time 0.3 differs from 0.1"),
])
def test_bad_results_are_one_line_errors(tmp_path, record, iou_type, expected):
    assert expected in _err(tmp_path, record, iou_type)


def test_bad_ground_truth_is_a_one_line_error(tmp_path):
    ds = _dataset(tmp_path / "ds", {0: ([0], [_gt(0, (0, 0, 100, 100))])}, [(0, 0)])
    res = _results(tmp_path / "res.json", [GOOD])
    path = ds / "test" / "000000" / "scene_gt_coco.json"
    good = json.loads(path.read_text())
    for content, expected in [
        ({k: v for k, v in good.items() if k != "annotations"}, "scene_gt_coco.json: field 'annotations': missing"),
        ({**good, "annotations": [{**good["annotations"][0], "segmentation": {"size": [H, W], "counts": [1]}}]},
         "scene_gt_coco.json: field 'annotations[0].segmentation.counts': runs sum to 1 px"),
        ({**good, "annotations": [{**good["annotations"][0], "image_id": 4}]},
         "field 'annotations[0].image_id': image 4 is not in 'images'"),
        ({**good, "annotations": [{**good["annotations"][0], "ignore": "yes"}]},
         "field 'annotations[0].ignore': expected true or false"),
    ]:
        path.write_text(json.dumps(content))
        with pytest.raises(FormatError) as e:
            coco.evaluate(ds, res, "test", "segm")
        assert expected in str(e.value) and "\n" not in str(e.value)
    path.unlink()
    with pytest.raises(FormatError, match="scene_gt_coco.json: file not found .*calc_gt_coco.py"):
        coco.evaluate(ds, res, "test", "segm")
    # a file of the older datagen (visible boxes): refused for amodal boxes, fine for visible ones
    path.write_text(json.dumps({**good, "info": {"description": "prima6d datagen", "version": "1"}}))
    with pytest.raises(FormatError, match="field 'info.version': written by an older datagen"):
        coco.evaluate(ds, res, "test", "bbox")
    assert coco.evaluate(ds, res, "test", "bbox", "visible").scores["AP"] >= 0
    with pytest.raises(ValueError, match="iou_type"):
        coco.evaluate(ds, res, "test", "keypoints")


def test_evaluate_command_scores_gt_as_results_and_refuses_a_bad_box_type(rendered, tmp_path):
    res = tmp_path / "gt_tiny-test.json"
    subprocess.run([sys.executable, "-m", "evaluation.gt_results", "--dataset", str(rendered), "--split", "test",
                    "--coco", "--out", str(res)], capture_output=True, text=True, timeout=120, check=True)
    exe = str(Path(sys.executable).parent / "evaluate")
    for metric in ("coco_bbox", "coco_segm"):
        r = subprocess.run([exe, "--metric", metric, "--dataset", str(rendered), "--results", str(res),
                            "--out", str(tmp_path / "ev")], capture_output=True, text=True, timeout=120, check=False)
        assert r.returncode == 0, r.stderr
        written = json.loads((tmp_path / "ev" / coco.scores_name(metric.removeprefix("coco_"), "amodal")).read_text())
        assert written["AP"] == 1.0
    r = subprocess.run([exe, "--metric", "coco_bbox", "--bbox", "tight", "--dataset", str(rendered), "--results",
                        str(res), "--out", str(tmp_path / "ev")], capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "--bbox" in r.stderr
