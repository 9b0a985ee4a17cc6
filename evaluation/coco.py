"""COCO 2D detection (bbox) and instance segmentation (segm) AP of BOP22 detection
results, as bop_toolkit ``scripts/eval_bop22_coco.py`` computes them.

Results (BOP22 2D detection, ``.json`` or ``.json.gz``): a JSON list of
``{scene_id, image_id, category_id, score, bbox, segmentation, time}`` where
``category_id`` is the object id, ``bbox`` is ``[x, y, w, h]`` in px (top-left corner,
COCO convention: a box of one pixel has w = h = 1), ``segmentation`` a COCO RLE
``{"size": [h, w], "counts": ...}`` of the image (counts a compressed string or a list
of run lengths, column-major, starting with zeros) and ``time`` the seconds spent on the
whole image (the same for every record of an image; -1 when unknown). Only the field of
the evaluated type is needed; ``[]`` / ``{}`` / absent means none (the record is then
left out of that type's AP).

Ground truth: ``SPLIT/SCENEID/scene_gt_coco.json`` of each scene (COCO instances, one
annotation per GT instance with a visible pixel: ``segmentation`` = RLE of
``mask_visib``, ``area`` = visible pixels, ``ignore`` = visib_fract < 0.1, ``bbox``
amodal; bop_toolkit ``scripts/calc_gt_coco.py``, and ``datagen`` writes the same).

Protocol (eval_bop22_coco.py with bop_toolkit's cocoapi fork):

1. Targets: only the images of the targets file (default
   ``DATASET/test_targets_bop19.json``, :func:`evaluation.bop.targets_path`) are scored;
   scenes in order of first appearance there. Results on other images of the split are
   left out (counted in a warning); results on images that do not exist are an error.
   Without a targets file every image of every scene is scored (warning).
2. One COCO ground truth: the scenes' images and annotations are concatenated; each
   scene's image ids are its BOP ``im_id`` plus an offset, the largest image id of the
   scenes before it plus one (the first scene keeps its ids), and results are mapped
   with the same offsets (``pycoco_utils.merge_coco_annotations``). Annotation ids are
   renumbered 1..N: COCOeval counts a match with annotation id 0 as no match.
3. Boxes (bbox AP only): ``amodal`` (default) takes the GT ``bbox`` of
   scene_gt_coco.json, the box of the whole silhouette inside the image (``mask/``);
   ``visible`` takes ``scene_gt_coco_modal.json`` (the toolkit's ``bbox_type modal``)
   when the scene has it, else the box of the GT segmentation (``mask_visib``), which
   is how the toolkit computes the modal boxes. segm AP uses the masks, never boxes.
4. Ignore: a GT annotation with ``"ignore": true`` (visible fraction below 0.1) is an
   ignore region: a detection matched to it is neither a true nor a false positive,
   and missing it is no miss. This is the toolkit's cocoapi fork (MartinSmeyer/cocoapi,
   ``COCOAPI_ISCROWD_AS_IGNORE=0``, its default): original pycocotools replaces every
   ``ignore`` flag by ``iscrowd`` and would score those instances as ordinary GT.
   ``iscrowd`` (0 in all BOP GT) keeps its COCO meaning for the IoU (intersection over
   the detection's area) and lets several detections match the region, but, as in the
   fork, a crowd region is ignored only when its ``ignore`` flag says so.
5. COCOeval with its defaults: IoU thresholds 0.50:0.05:0.95, 101 recall points,
   areas small < 32^2 < medium < 96^2 < large (px; GT: the ``area`` field, visible
   pixels; detections: ``w * h`` of their box, or the mask area when a segm record has
   no box, as pycocotools ``loadRes`` does), at most 1 / 10 / 100 detections per image
   and category. A score of -1 means that nothing was there to score (no GT in that area
   range), as in COCO.

Scores (the toolkit's ``scores_bop22_coco_{bbox|segm}.json`` keys): AP, AP50, AP75,
AP_small, AP_medium, AP_large, AR1, AR10, AR100, AR_small, AR_medium, AR_large and
average_time_per_image (s; -1 when a time is unknown), plus ``per_object``
(AP, AP50, AP75, AR100 of each object id with GT). Differences from the toolkit: a
record for an image that is not in the dataset, or of an unknown category, is an error
here (the toolkit drops or asserts); an empty results list scores 0 (the toolkit
refuses the file); the scores file is ``scores_coco_{bbox|segm}.json``
(``scores_coco_bbox_visible.json`` for visible boxes).
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import bop
from .bop.validate import FormatError, as_float, as_int, load_json, require

IOU_TYPES = ("bbox", "segm")
BBOX_TYPES = ("amodal", "visible")
#: COCOeval.stats in order, named as bop_toolkit's scores file names them.
SCORE_KEYS = ("AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large",
              "AR1", "AR10", "AR100", "AR_small", "AR_medium", "AR_large")
#: ``info`` of the scene_gt_coco.json files datagen wrote before its boxes were amodal.
_DATAGEN_V1 = ("prima6d datagen", "1")


@dataclass(frozen=True)
class Detection:
    """One 2D detection (a record of a BOP22 results file).

    Attributes:
        scene_id: BOP scene id.
        im_id: image id in the scene (``image_id`` in the file).
        obj_id: object id (``category_id`` in the file).
        score: confidence; higher first.
        bbox: (x, y, w, h) px, or None when the record has no box.
        segmentation: COCO RLE ``{"size": [h, w], "counts": str | list[int]}``, or None.
        time: seconds spent on the whole image, -1 when unknown.
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    bbox: tuple[float, float, float, float] | None = None
    segmentation: dict | None = None
    time: float = -1.0

    def to_json(self) -> dict:
        """The BOP22 record (``bbox`` ``[]`` and ``segmentation`` ``{}`` when absent)."""
        return {"scene_id": self.scene_id, "image_id": self.im_id, "category_id": self.obj_id,
                "score": self.score, "bbox": list(self.bbox) if self.bbox is not None else [],
                "segmentation": dict(self.segmentation) if self.segmentation is not None else {},
                "time": self.time}


@dataclass
class CocoScores:
    """COCO AP/AR of one results file for one annotation type.

    Attributes:
        iou_type: "bbox" or "segm".
        bbox: "amodal" or "visible" (the GT boxes of bbox AP).
        scores: SCORE_KEYS and ``average_time_per_image`` -> value (AP/AR in [0, 1], -1
            where nothing was scored).
        per_object: object id -> {AP, AP50, AP75, AR100}, for the objects with GT.
        n_images: scored images; n_gt: GT annotations in them (ignore regions included);
        n_detections: detections scored (after leaving out non-target images).
        warnings: one line each.
    """

    iou_type: str
    bbox: str
    scores: dict[str, float] = field(default_factory=dict)
    per_object: dict[int, dict[str, float]] = field(default_factory=dict)
    n_images: int = 0
    n_gt: int = 0
    n_detections: int = 0
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        """The scores file content: the toolkit's keys at the top level, then the rest."""
        out: dict[str, Any] = dict(self.scores)
        out["per_object"] = {str(k): v for k, v in sorted(self.per_object.items())}
        out.update(iou_type=self.iou_type, bbox_type=self.bbox if self.iou_type == "bbox" else None,
                   images_count=self.n_images, gt_count=self.n_gt, detections_count=self.n_detections,
                   warnings=self.warnings)
        return out


def scores_name(iou_type: str, bbox: str = "amodal") -> str:
    """``scores_coco_bbox.json``, ``scores_coco_bbox_visible.json`` or ``scores_coco_segm.json``."""
    _check_types(iou_type, bbox)
    return f"scores_coco_{iou_type}{'_visible' if iou_type == 'bbox' and bbox == 'visible' else ''}.json"


def write_scores(out_dir: str | Path, scores: CocoScores) -> Path:
    """Write ``OUT_DIR/scores_name(...)`` atomically.

    Args:
        out_dir: the output folder (created if needed).
        scores: what :func:`evaluate` returned.

    Returns:
        The path written.
    """
    path = Path(out_dir) / scores_name(scores.iou_type, scores.bbox)
    bop.write_json(path, scores.to_json())
    return path


# ----------------------------------------------------------------------------- RLE


def rle_counts(counts: str, path: Path, fld: str) -> list[int]:
    """Run lengths of a compressed COCO RLE string (pycocotools ``rleFrString``).

    Each run is a little-endian sequence of 6-bit characters (value + 48; bit 5: more
    follow, bit 4 of the last: negative); from the fourth run on, the value is a
    difference to the run two places before.

    Args:
        counts: the string.
        path, fld: file and field for the error message.

    Returns:
        The run lengths.

    Raises:
        FormatError: a character outside '0'..'o' or a truncated run.
    """
    out: list[int] = []
    shift = x = 0
    more = False
    for k, ch in enumerate(counts):
        c = ord(ch) - 48
        if not 0 <= c < 64:
            raise FormatError(path, fld, f"not a COCO RLE string (character {ch!r} at {k})")
        x |= (c & 0x1F) << shift
        shift += 5
        more = bool(c & 0x20)
        if not more:
            if c & 0x10:
                x |= -1 << shift
            if len(out) > 2:
                x += out[-2]
            out.append(x)
            x = shift = 0
    if more:
        raise FormatError(path, fld, "not a COCO RLE string (it ends inside a run)")
    return out


def check_rle(seg: Any, path: Path, fld: str, size: tuple[int, int] | None = None) -> dict:
    """Check a COCO RLE ``{"size": [h, w], "counts": str | list[int]}``.

    Args:
        seg: the JSON value.
        path, fld: file and field for the error message.
        size: (h, w) px the mask must have, or None.

    Returns:
        The RLE (a new dict; list counts as ints).

    Raises:
        FormatError: not an RLE, negative runs, runs not summing to h * w, wrong size.
    """
    if not isinstance(seg, dict):
        raise FormatError(path, fld, f"expected a COCO RLE {{size, counts}}, got {type(seg).__name__}")
    sz = require(seg, "size", path, fld)
    if not isinstance(sz, list) or len(sz) != 2:
        raise FormatError(path, f"{fld}.size", f"expected [height, width], got {sz!r}")
    h, w = (as_int(v, path, f"{fld}.size", minimum=0) for v in sz)
    if size is not None and (h, w) != tuple(size):
        raise FormatError(path, f"{fld}.size", f"mask is {h}x{w} px (h x w), the image {size[0]}x{size[1]}")
    counts = require(seg, "counts", path, fld)
    if isinstance(counts, str):
        runs = rle_counts(counts, path, f"{fld}.counts")
    elif isinstance(counts, list):
        if not all(type(v) is int for v in counts):  # the fast path of GT files; else ints like 3.0
            counts = [as_int(v, path, f"{fld}.counts", minimum=0) for v in counts]
        runs = counts
    else:
        raise FormatError(path, f"{fld}.counts", f"expected a string or a list of run lengths, got {counts!r:.40}")
    if any(r < 0 for r in runs):
        raise FormatError(path, f"{fld}.counts", "negative run length")
    if sum(runs) != h * w:
        raise FormatError(path, f"{fld}.counts", f"runs sum to {sum(runs)} px, not h * w = {h * w}")
    return {"size": [h, w], "counts": counts}


def mask_rle(mask: np.ndarray) -> dict:
    """Compressed COCO RLE of a boolean (H, W) mask (counts as a str, JSON-ready)."""
    from pycocotools import mask as mask_utils

    r = mask_utils.encode(np.asfortranarray(np.asarray(mask, dtype=np.uint8)))
    return {"size": [int(r["size"][0]), int(r["size"][1])], "counts": r["counts"].decode("ascii")}


def rle_bbox(seg: dict) -> tuple[float, float, float, float]:
    """(x, y, w, h) px of the set pixels of an RLE (COCO convention, (0, 0, 0, 0) if none)."""
    from pycocotools import mask as mask_utils

    x, y, w, h = (float(v) for v in mask_utils.toBbox(_pyrle(seg)))
    return x, y, w, h


def as_rle(seg: dict | list, width: int, height: int) -> dict:
    """A COCO segmentation as an RLE dict: RLEs unchanged, polygons (px) rasterized by
    pycocotools into a compressed RLE of the (height, width) image."""
    if isinstance(seg, dict):
        return seg
    from pycocotools import mask as mask_utils

    r = mask_utils.merge(mask_utils.frPyObjects(seg, height, width))
    return {"size": [int(r["size"][0]), int(r["size"][1])], "counts": r["counts"].decode("ascii")}


def _pyrle(seg: dict) -> dict:
    """An RLE pycocotools' C functions take (uncompressed counts converted)."""
    from pycocotools import mask as mask_utils

    if isinstance(seg["counts"], list):
        h, w = seg["size"]
        return mask_utils.frPyObjects(seg, h, w)
    return {"size": seg["size"], "counts": seg["counts"].encode("ascii")
            if isinstance(seg["counts"], str) else seg["counts"]}


def detection_from_mask(scene_id: int, im_id: int, obj_id: int, score: float, mask: np.ndarray,
                        time: float = -1.0, bbox: tuple[float, float, float, float] | None = None) -> Detection:
    """A detection from a predicted instance mask.

    Args:
        scene_id, im_id, obj_id: where and what.
        score: confidence.
        mask: (H, W) bool, the image's size.
        time: seconds spent on the whole image, -1 unknown.
        bbox: (x, y, w, h) px, e.g. a predicted amodal box; default the mask's box.

    Returns:
        The Detection, with a compressed RLE.
    """
    seg = mask_rle(mask)
    return Detection(int(scene_id), int(im_id), int(obj_id), float(score),
                     rle_bbox(seg) if bbox is None else tuple(float(v) for v in bbox), seg, float(time))


# ----------------------------------------------------------------------------- results files


def _detection(e: Any, path: Path, f: str) -> Detection:
    ids = [as_int(require(e, k, path, f), path, f"{f}.{k}", minimum=m)
           for k, m in (("scene_id", 0), ("image_id", 0), ("category_id", 0))]
    score = as_float(require(e, "score", path, f), path, f"{f}.score")
    box = e.get("bbox")
    if box is not None and box != []:
        if not isinstance(box, list) or len(box) != 4:
            raise FormatError(path, f"{f}.bbox", f"expected [x, y, w, h] (px), got {box!r:.60}")
        box = tuple(as_float(v, path, f"{f}.bbox") for v in box)
        if box[2] < 0 or box[3] < 0:
            raise FormatError(path, f"{f}.bbox", f"negative width or height in {list(box)}")
    else:
        box = None
    seg = e.get("segmentation")
    seg = check_rle(seg, path, f"{f}.segmentation") if seg not in (None, {}, []) else None
    t = as_float(e["time"], path, f"{f}.time") if e.get("time") is not None else -1.0
    return Detection(ids[0], ids[1], ids[2], score, box, seg, t)


def check_detections(records: list[Any], path: str | Path = "results") -> list[Detection]:
    """Validate BOP22 records (JSON values or Detections) and return Detections.

    Checks types and ranges, RLE consistency (runs summing to h * w) and the BOP rule of
    one time per image (within 1 ms).

    Args:
        records: the file's list.
        path: the file, named in error messages.

    Returns:
        One Detection per record, in order.

    Raises:
        FormatError: with the record index and field, e.g. ``[3].segmentation.counts``.
    """
    path = Path(path)
    if not isinstance(records, list):
        raise FormatError(path, None, "expected a JSON list of detections "
                          "({scene_id, image_id, category_id, score, bbox, segmentation, time})")
    out = []
    times: dict[tuple[int, int], float] = {}
    for i, e in enumerate(records):
        d = _detection(e.to_json() if isinstance(e, Detection) else e, path, f"[{i}]")
        key = (d.scene_id, d.im_id)
        if key in times and abs(times[key] - d.time) > 1e-3:
            raise FormatError(path, f"[{i}].time", f"time {d.time} differs from {times[key]} of another detection "
                              f"in scene {d.scene_id} image {d.im_id} (one time per image)")
        times.setdefault(key, d.time)
        out.append(d)
    return out


def read_detections(path: str | Path) -> list[Detection]:
    """Read a BOP22 2D-detection results file (``.json`` or ``.json.gz``), checked as
    :func:`check_detections` does.

    Args:
        path: e.g. ``METHOD_DATASET-SPLIT.json``.

    Returns:
        The detections in file order.
    """
    path = Path(path)
    return check_detections(load_json(path), path)


def write_detections(path: str | Path, detections: list[Detection]) -> None:
    """Write detections as a BOP22 results file (one record per line), atomically.

    Args:
        path: the ``.json`` file.
        detections: e.g. from :func:`detection_from_mask` or
            :func:`evaluation.gt_results.gt_detections`.
    """
    bop.write_json(path, [d.to_json() for d in detections])


# ----------------------------------------------------------------------------- ground truth


@dataclass
class SceneCoco:
    """The checked COCO GT of one scene.

    Attributes:
        path: the file read.
        images: im_id -> (width, height) px, in file order.
        annotations: dicts with image_id (im_id), category_id, bbox [x, y, w, h] px (the
            requested type), area (px), iscrowd, ignore (bool), segmentation (RLE or
            polygons), in file order.
        categories: category id -> its entry.
    """

    path: Path
    images: dict[int, tuple[int, int]]
    annotations: list[dict]
    categories: dict[int, dict]


def read_scene_coco(path: str | Path, bbox: str | None = "amodal") -> SceneCoco:
    """Read and check a scene_gt_coco.json (or scene_gt_coco_modal.json).

    Args:
        path: the file.
        bbox: "amodal" keeps the file's boxes, refusing the visible boxes of datagen's
            version-1 files; "visible" replaces them by the boxes of the segmentations
            (px, COCO convention); None keeps the file's boxes (a modal file, segm AP).

    Returns:
        The SceneCoco.

    Raises:
        FormatError: naming the file and the field.
    """
    path = Path(path)
    data = load_json(path)
    if not isinstance(data, dict):
        raise FormatError(path, None, "expected a COCO object {images, annotations, categories}")
    info = data.get("info") or {}
    if bbox == "amodal" and isinstance(info, dict) and (info.get("description"), str(info.get("version"))) == _DATAGEN_V1:
        raise FormatError(path, "info.version", "written by an older datagen whose boxes are the visible ones: "
                          "render the split again for amodal boxes, or score visible boxes")
    images: dict[int, tuple[int, int]] = {}
    for i, im in enumerate(_list(data, "images", path)):
        f = f"images[{i}]"
        im_id = as_int(require(im, "id", path, f), path, f"{f}.id", minimum=0)
        if im_id in images:
            raise FormatError(path, f"{f}.id", f"duplicate image id {im_id}")
        images[im_id] = tuple(as_int(require(im, k, path, f), path, f"{f}.{k}", minimum=1)
                              for k in ("width", "height"))
    cats: dict[int, dict] = {}
    for i, c in enumerate(_list(data, "categories", path)):
        cid = as_int(require(c, "id", path, f"categories[{i}]"), path, f"categories[{i}].id", minimum=0)
        cats[cid] = {"id": cid, "name": str(c.get("name", cid)), "supercategory": str(c.get("supercategory", ""))}
    anns = []
    for i, a in enumerate(_list(data, "annotations", path)):
        f = f"annotations[{i}]"
        im_id = as_int(require(a, "image_id", path, f), path, f"{f}.image_id", minimum=0)
        if im_id not in images:
            raise FormatError(path, f"{f}.image_id", f"image {im_id} is not in 'images'")
        cid = as_int(require(a, "category_id", path, f), path, f"{f}.category_id", minimum=0)
        if cid not in cats:
            raise FormatError(path, f"{f}.category_id", f"category {cid} is not in 'categories'")
        w, h = images[im_id]
        seg = require(a, "segmentation", path, f)
        if isinstance(seg, list):
            for j, poly in enumerate(seg):
                if not isinstance(poly, list) or len(poly) < 6 or len(poly) % 2:
                    raise FormatError(path, f"{f}.segmentation[{j}]", "a polygon needs >= 3 (x, y) points")
                [as_float(v, path, f"{f}.segmentation[{j}]") for v in poly]
        else:
            seg = check_rle(seg, path, f"{f}.segmentation", (h, w))
        box = require(a, "bbox", path, f)
        if not isinstance(box, list) or len(box) != 4:
            raise FormatError(path, f"{f}.bbox", f"expected [x, y, w, h] (px), got {box!r:.60}")
        box = [as_float(v, path, f"{f}.bbox") for v in box]
        if bbox == "visible":
            box = list(rle_bbox(as_rle(seg, w, h)))
        ignore, crowd = a.get("ignore", False), a.get("iscrowd", 0)
        if not _flag(ignore):
            raise FormatError(path, f"{f}.ignore", f"expected true or false, got {ignore!r}")
        if not _flag(crowd):
            raise FormatError(path, f"{f}.iscrowd", f"expected 0 or 1, got {crowd!r}")
        anns.append({"image_id": im_id, "category_id": cid, "bbox": box, "segmentation": seg,
                     "area": as_float(require(a, "area", path, f), path, f"{f}.area"),
                     "iscrowd": int(crowd), "ignore": bool(ignore)})
    return SceneCoco(path, images, anns, cats)


def _flag(v: Any) -> bool:
    return isinstance(v, bool) or (type(v) is int and v in (0, 1))


def _list(data: dict, key: str, path: Path) -> list:
    v = require(data, key, path, "")
    if not isinstance(v, list):
        raise FormatError(path, key, f"expected a list, got {type(v).__name__}")
    return v


def scene_coco_path(dataset: str | Path, split: str, scene_id: int, bbox: str = "amodal") -> Path:
    """The GT file of a scene: scene_gt_coco_modal.json for visible boxes when it
    exists (bop_toolkit's modal file), else scene_gt_coco.json."""
    sdir = bop.scene_dir(dataset, split, scene_id)
    modal = sdir / "scene_gt_coco_modal.json"
    return modal if bbox == "visible" and modal.is_file() else sdir / "scene_gt_coco.json"


def load_scene_coco(dataset: str | Path, split: str, scene_id: int, iou_type: str = "bbox",
                    bbox: str = "amodal") -> SceneCoco:
    """The checked GT of one scene for ``iou_type`` (boxes of type ``bbox`` for bbox AP).

    Args:
        dataset: BOP dataset folder.
        split: split folder name, e.g. "test".
        scene_id: the scene.
        iou_type: "bbox" or "segm".
        bbox: "amodal" or "visible".

    Returns:
        The SceneCoco (see :func:`read_scene_coco`).
    """
    _check_types(iou_type, bbox)
    path = scene_coco_path(dataset, split, scene_id, bbox if iou_type == "bbox" else "amodal")
    if not path.is_file():
        raise FormatError(path, None, "file not found (datagen writes it; for a BOP dataset without it, "
                          "bop_toolkit scripts/calc_gt_coco.py makes it)")
    if iou_type == "segm" or path.name == "scene_gt_coco_modal.json":
        return read_scene_coco(path, None)  # segm: boxes unused; modal file: the toolkit's visible boxes
    return read_scene_coco(path, bbox)


def target_images(dataset: str | Path, split: str, targets_file: str | Path | None = None
                  ) -> tuple[dict[int, list[int] | None], Path | None]:
    """The images to score, by scene, as the toolkit orders them.

    Args:
        dataset, split: the BOP split.
        targets_file: a BOP19 targets file; default ``bop.targets_path(dataset, split)``,
            and when that does not exist, every image of every scene.

    Returns:
        (scene_id -> im_ids, both in order of first appearance, or scene_id -> None for
        all the images of its scene_gt_coco.json; the targets file read, or None).
    """
    tfile = Path(targets_file) if targets_file else bop.targets_path(dataset, split)
    if targets_file is None and not tfile.is_file():
        return dict.fromkeys(bop.list_scenes(dataset, split)), None
    out: dict[int, dict[int, None]] = {}
    for t in bop.read_targets(tfile):
        out.setdefault(t.scene_id, {})[t.im_id] = None
    return {s: list(ims) for s, ims in out.items()}, tfile


# ----------------------------------------------------------------------------- evaluation


def _check_types(iou_type: str, bbox: str) -> None:
    if iou_type not in IOU_TYPES:
        raise ValueError(f"iou_type must be one of {IOU_TYPES}, got {iou_type!r}")
    if bbox not in BBOX_TYPES:
        raise ValueError(f"bbox must be one of {BBOX_TYPES}, got {bbox!r}")


def _cocoeval_class():
    from pycocotools.cocoeval import COCOeval

    class BopCOCOeval(COCOeval):
        """COCOeval whose GT ignore flags are the annotations' ``ignore`` (bop_toolkit's fork)."""

        def _prepare(self) -> None:
            super()._prepare()  # sets gt['ignore'] = iscrowd, as original COCO does
            for gts in self._gts.values():
                for g in gts:
                    g["ignore"] = int(g["bop_ignore"])

    return BopCOCOeval


def _coco(dataset: dict):
    from pycocotools.coco import COCO

    c = COCO()
    c.dataset = dataset
    c.createIndex()
    return c


def evaluate(dataset: str | Path, results: str | Path | list[Detection] | list[dict], split: str = "test",
             iou_type: str = "bbox", bbox: str = "amodal", targets_file: str | Path | None = None) -> CocoScores:
    """COCO AP/AR of BOP22 detections on a BOP split (module docstring: the protocol).

    Args:
        dataset: BOP dataset folder (SPLIT/SCENEID/scene_gt_coco.json, targets file).
        results: a BOP22 results file (.json / .json.gz), or its records / Detections.
        split: split folder, e.g. "test".
        iou_type: "bbox" (2D detection) or "segm" (instance segmentation).
        bbox: GT boxes of bbox AP, "amodal" (default, as the toolkit) or "visible".
        targets_file: default ``DATASET/test_targets_bop19.json`` (every image if absent).

    Returns:
        CocoScores; pycocotools' printing is captured, not shown.

    Raises:
        FormatError: bad results or GT (file and field named), a result for an image
            that is not in the dataset, an unknown category id.
        ValueError: unknown iou_type or bbox.
    """
    _check_types(iou_type, bbox)
    dataset = Path(dataset)
    rpath = Path(results) if isinstance(results, (str, Path)) else Path("results")
    dets = read_detections(rpath) if isinstance(results, (str, Path)) else check_detections(list(results), rpath)
    warnings: list[str] = []
    targets, tfile = target_images(dataset, split, targets_file)
    if tfile is None:
        warnings.append(f"no {bop.targets_path(dataset, split).name}: every image of split {split} is scored")

    # 1-2. the scenes' GT merged into one COCO dataset, image ids offset per scene
    images, anns, cats = [], [], {}
    existing: dict[int, set[int]] = {}  # scene -> its image ids (GT and scene_camera.json / rgb/)
    id_of: dict[tuple[int, int], int] = {}
    size_of: dict[int, tuple[int, int]] = {}
    for s, ims in targets.items():
        sc = load_scene_coco(dataset, split, s, iou_type, bbox)
        existing[s] = set(sc.images)
        ims = list(sc.images) if ims is None else ims
        for im in ims:
            if im not in sc.images:
                raise FormatError(tfile or sc.path, f"scene {s} image {im}",
                                  f"target image not in {sc.path.name} of scene {s}")
        offset = max(id_of.values()) + 1 if id_of else 0
        keep = set(ims)
        for im, (w, h) in sc.images.items():
            if im in keep:
                id_of[s, im] = im + offset
                size_of[im + offset] = (h, w)
                images.append({"id": im + offset, "width": w, "height": h})
        for a in sc.annotations:
            if a["image_id"] in keep:
                anns.append({**a, "id": len(anns) + 1, "image_id": id_of[s, a["image_id"]],
                             "bop_ignore": a["ignore"]})
        for cid, c in sc.categories.items():
            cats.setdefault(cid, c)

    # the detections of the scored images; the rest must at least exist
    split_scenes = set(bop.list_scenes(dataset, split))
    kept: list[tuple[int, Detection]] = []
    n_other = n_nofield = 0
    for i, d in enumerate(dets):
        if d.scene_id not in split_scenes:
            raise FormatError(rpath, f"[{i}].scene_id", f"scene {d.scene_id} is not in {dataset}/{split}")
        if d.obj_id not in cats:
            raise FormatError(rpath, f"[{i}].category_id",
                              f"unknown category id {d.obj_id} (ground truth: {sorted(cats)})")
        if (d.scene_id, d.im_id) not in id_of:
            if d.im_id not in existing.get(d.scene_id, ()):
                existing.setdefault(d.scene_id, set()).update(_scene_images(dataset, split, d.scene_id))
            if d.im_id not in existing[d.scene_id]:
                raise FormatError(rpath, f"[{i}].image_id",
                                  f"image {d.im_id} is not in scene {d.scene_id} of {dataset}/{split}")
            n_other += 1
            continue
        img = id_of[d.scene_id, d.im_id]
        if iou_type == "segm" and d.segmentation is not None and tuple(d.segmentation["size"]) != size_of[img]:
            h, w = size_of[img]
            raise FormatError(rpath, f"[{i}].segmentation.size",
                              f"mask is {d.segmentation['size'][0]}x{d.segmentation['size'][1]} px (h x w), "
                              f"image {d.im_id} of scene {d.scene_id} is {h}x{w}")
        if (d.bbox if iou_type == "bbox" else d.segmentation) is None:
            n_nofield += 1
            continue
        kept.append((img, d))
    if n_other:
        warnings.append(f"{n_other} detections are in images that are not targets: left out")
    if n_nofield:
        warnings.append(f"{n_nofield} detections have no {'bbox' if iou_type == 'bbox' else 'segmentation'}: "
                        f"left out of {iou_type} AP")

    dt_anns = []
    for k, (img, d) in enumerate(kept):
        a: dict[str, Any] = {"id": k + 1, "image_id": img, "category_id": d.obj_id, "score": d.score, "iscrowd": 0}
        if iou_type == "bbox":
            a["bbox"], a["area"] = list(d.bbox), d.bbox[2] * d.bbox[3]
        else:
            from pycocotools import mask as mask_utils

            a["segmentation"] = _pyrle(d.segmentation)
            a["bbox"] = list(d.bbox) if d.bbox is not None else list(rle_bbox(d.segmentation))
            a["area"] = d.bbox[2] * d.bbox[3] if d.bbox is not None else float(mask_utils.area(a["segmentation"]))
        dt_anns.append(a)

    categories = [cats[c] for c in sorted(cats)]
    out = CocoScores(iou_type, bbox, n_images=len(images), n_gt=len(anns), n_detections=len(dt_anns),
                     warnings=warnings)
    with contextlib.redirect_stdout(io.StringIO()):
        gt = _coco({"images": images, "annotations": anns, "categories": categories})
        dt = _coco({"images": images, "annotations": dt_anns, "categories": categories})
        ev = _cocoeval_class()(gt, dt, iou_type)
        ev.params.imgIds = sorted(gt.getImgIds())
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    out.scores = {k: float(v) for k, v in zip(SCORE_KEYS, ev.stats)}
    times = {(d.scene_id, d.im_id): d.time for d in dets}
    out.scores["average_time_per_image"] = (float(np.mean(list(times.values())))
                                            if times and min(times.values()) >= 0 else -1.0)
    out.per_object = _per_object(ev)
    return out


def _scene_images(dataset: Path, split: str, scene_id: int) -> list[int]:
    """Image ids of scene_camera.json (else rgb/); none when the scene has neither."""
    try:
        return bop.list_images(bop.scene_dir(dataset, split, scene_id))
    except FormatError:
        return []


def _per_object(ev) -> dict[int, dict[str, float]]:
    """AP, AP50, AP75, AR100 per category over all areas (COCOeval.eval arrays)."""
    p = ev.params
    prec, rec = ev.eval["precision"], ev.eval["recall"]  # [T, R, K, A, M], [T, K, A, M]
    t50, t75 = (int(np.argmin(np.abs(p.iouThrs - v))) for v in (0.5, 0.75))
    out = {}
    for k, cid in enumerate(p.catIds):
        r = rec[:, k, 0, -1]
        if not (r > -1).any():
            continue  # no GT of this object
        out[int(cid)] = {"AP": _mean(prec[:, :, k, 0, -1]), "AP50": _mean(prec[t50, :, k, 0, -1]),
                         "AP75": _mean(prec[t75, :, k, 0, -1]), "AR100": _mean(r)}
    return out


def _mean(a: np.ndarray) -> float:
    v = a[a > -1]
    return float(np.mean(v)) if v.size else -1.0

