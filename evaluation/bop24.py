"""BOP24 6D object detection: the mAP of MSSD and MSPD, exactly as bop_toolkit computes it.

The steps follow bop_toolkit's ``scripts/eval_bop24_pose.py``, which runs
``scripts/eval_calc_errors.py`` and ``scripts/eval_calc_scores.py`` with
``--eval_mode=detection --n_top=0 --visib_gt_min=0.1`` for each error type and
threshold, and whose scores come from ``bop_toolkit_lib/pose_matching.py``
(``match_poses_scene``, ``match_poses``) and ``bop_toolkit_lib/score.py``
(``calc_pose_detection_scores``, ``calc_ap``):

1. Targets (``test_targets_bop24.json``) are images (``{scene_id, im_id}``; see
   :func:`evaluation.bop.read_targets_bop24`). Estimates (``inout.load_bop_results`` with
   ``max_num_estimates_per_image``): per image only the 100 of highest score are kept
   (200 for XYZ-IBD), by a stable sort, so ties keep file order.
2. Errors (``eval_calc_errors.py``, detection mode): in each target image, for every
   object that has GT there (``inout.get_im_targets``: all GT, whatever their
   visibility), every estimate of the object (n_top = 0) gets its MSSD (mm; inf when
   the centres are one diameter apart or more) and MSPD (px) against every GT instance
   of the object, on the eval models with the symmetries discretized at 0.01 x diameter
   (:func:`evaluation.geometry.symmetry.symmetry_transforms`). They are computed by
   :func:`evaluation.bop19.scene_errors` with inst_count 0 (all estimates), cached per
   scene. Estimates of objects without GT in their image get no error and are not
   counted at all (not even as false positives), nor are those of non-target images.
3. Matching (``eval_calc_scores.py``, ``pose_matching.match_poses``), for each threshold
   separately: errors are normalized (MSSD / diameter; MSPD x 640 / image width; the
   ``_mm`` variant keeps MSSD in mm); in each image and for each object, the estimates in
   order of decreasing score (stable) each take the not yet matched GT instance with the
   lowest error if it is below the threshold (strictly; ties: lowest GT id). Every GT
   instance can be matched, whatever its visibility.
4. Scores (``score.calc_pose_detection_scores``), per object over the whole dataset: GT
   instances with ``visib_fract >= 0.1`` (scene_gt_info.json) are the targets; an
   estimate matched to one is a true positive, one matched to a less visible GT is
   ignored, an unmatched one is a false positive. The estimates are sorted by decreasing
   score (stable, in the order scene, image, then score, as the toolkit lists them), and
   AP is COCO's 101-point interpolated precision (``score.calc_ap``): the mean over
   recall thresholds r = 0, 0.01, .., 1 of the highest precision at recall >= r (0 when
   none).
5. ``eval_bop24_pose.py``: per object the mean AP over the 10 thresholds (MSSD 0.05 ..
   0.50 x diameter, MSSD_mm 2 .. 20 mm, MSPD 5 .. 50 px); objects without targets are
   skipped; the mAP of an error type is the mean over objects (in increasing id).

Output keys as the toolkit's ``scores_bop24.json``: ``bop24_mAP_mssd``,
``bop24_mAP_mssd_mm``, ``bop24_mAP_mspd``, ``bop24_mAP`` (mean of the MSSD and MSPD
mAPs), ``bop25_mAP`` (the MSSD mAP alone), ``bop25_mAP_mm`` (the MSSD_mm mAP) and
``bop24_average_time_per_image`` (-1 when some estimate has no time).
"""

from __future__ import annotations

import hashlib
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import bop, bop19
from .bop.validate import FormatError, as_float, as_int, int_key, load_json, require

#: The ``--metric`` names of the BOP24 family.
METRICS = ("bop24", "bop24_mssd", "bop24_mspd", "bop25_mm")
#: Curves (error variants) each metric needs.
METRIC_CURVES = {"bop24": ("mssd", "mssd_mm", "mspd"), "bop24_mssd": ("mssd",), "bop24_mspd": ("mspd",),
                 "bop25_mm": ("mssd_mm",)}
#: Thresholds of correctness, the exact floats of eval_bop24_pose.py (MSSD x diameter, mm, px).
MSSD_THS = np.arange(0.05, 0.51, 0.05)
MSSD_MM_THS = np.arange(2, 21, 2).astype(np.float64)
MSPD_THS = np.arange(5, 51, 5).astype(np.float64)
#: GT instances visible less than this (visib_fract) are no targets; estimates matched to them are ignored.
VISIB_GT_MIN = 0.1
#: inout.load_bop_results' max_num_estimates_per_image of the detection tasks (200 for XYZ-IBD).
MAX_ESTIMATES_PER_IMAGE = 100
MAX_ESTIMATES_PER_IMAGE_BY_DATASET = {"xyzibd": 200}
#: COCO's recall thresholds (score.calc_ap).
RECALL_THS = np.linspace(0.0, 1.00, 101, endpoint=True)


@dataclass(frozen=True)
class Curve:
    """One error variant: its error type, thresholds and normalization ("diameter", "width" or None)."""

    error_type: str
    thresholds: np.ndarray
    normalize: str | None


CURVES = {"mssd": Curve("mssd", MSSD_THS, "diameter"), "mssd_mm": Curve("mssd", MSSD_MM_THS, None),
          "mspd": Curve("mspd", MSPD_THS, "width")}


def is_bop24(spec: str) -> bool:
    """Whether a ``--metric`` spec names any metric of the BOP24 family."""
    return any(s.strip() in METRICS for s in spec.split(","))


def parse_metrics(spec: str) -> tuple[str, ...]:
    """A comma-separated list of METRICS (not mixed with the BOP19 ones).

    Args:
        spec: e.g. ``"bop24"`` or ``"bop24_mssd,bop25_mm"``.

    Returns:
        The metric names, in the given order.
    """
    names = [s.strip() for s in spec.split(",") if s.strip()]
    bad = [n for n in names if n not in METRICS]
    if bad or not names:
        raise ValueError(f"unknown or mixed metric(s) {bad or spec!r}: the BOP24 family ({', '.join(METRICS)}) "
                         "is evaluated on its own")
    return tuple(names)


def max_estimates_per_image(dataset: str | Path) -> int:
    """The toolkit's per-image cap for a dataset folder (name up to the first '-')."""
    return MAX_ESTIMATES_PER_IMAGE_BY_DATASET.get(Path(dataset).name.split("-")[0], MAX_ESTIMATES_PER_IMAGE)


def cap_estimates(ests: Sequence[bop.Estimate], max_per_image: int | None) -> list[bop.Estimate]:
    """Keep per image the ``max_per_image`` estimates of highest score (bop_toolkit
    ``inout.load_bop_results``: a stable sort by decreasing score, so among equal
    scores the first in the file are kept).

    Args:
        ests: estimates in file order.
        max_per_image: the cap; None keeps everything.

    Returns:
        The kept estimates, in file order.
    """
    if max_per_image is None:
        return list(ests)
    by_im: dict[tuple[int, int], list[int]] = defaultdict(list)
    for k, e in enumerate(ests):
        by_im[(e.scene_id, e.im_id)].append(k)
    keep = np.zeros(len(ests), bool)
    for ks in by_im.values():
        top = sorted(ks, key=lambda k: -ests[k].score)[:max_per_image]
        keep[top] = True
    return [e for e, k in zip(ests, keep) if k]


def average_precision(recalls: np.ndarray, precisions: np.ndarray) -> float:
    """COCO's 101-point interpolated AP (bop_toolkit ``score.calc_ap``).

    The precision/recall points are extended by (0, 0) and (1, 0); for each recall
    threshold r in ``RECALL_THS`` the interpolated precision is the highest precision of
    the points with recall >= r; AP is their mean.

    Args:
        recalls: (n,) non-decreasing recalls in [0, 1] (cumulative TP / targets).
        precisions: (n,) precisions in [0, 1] at the same points.

    Returns:
        AP in [0, 1].
    """
    mrec = np.concatenate(([0.0], np.asarray(recalls, np.float64), [1.0]))
    mpre = np.concatenate(([0.0], np.asarray(precisions, np.float64), [0.0]))
    # highest precision at recall >= r: a suffix maximum from the first point reaching r
    suffix_max = np.maximum.accumulate(mpre[::-1])[::-1]
    first = np.searchsorted(mrec, RECALL_THS, side="left")
    return float(np.mean(suffix_max[first]))


def greedy_match(errors: np.ndarray, threshold: float) -> np.ndarray:
    """bop_toolkit ``pose_matching.match_poses`` for the estimates of one object in one image.

    Args:
        errors: (n_est, n_gt) normalized errors, rows in decreasing score, columns in
            increasing GT id (inf allowed).
        threshold: threshold of correctness (same unit).

    Returns:
        (n_est,) int: the matched column of each estimate, -1 when unmatched. Each row in
        turn takes the free column of lowest error below the threshold (strictly; ties:
        lowest column).
    """
    n_est, n_gt = errors.shape
    out = np.full(n_est, -1, int)
    if n_gt == 1:
        ok = np.flatnonzero(errors[:, 0] < threshold)
        if len(ok):
            out[ok[0]] = 0
        return out
    free = np.ones(n_gt, bool)
    for i in range(n_est):
        row = np.where(free, errors[i], np.inf)
        j = int(np.argmin(row))  # the first of equal minima: the lowest GT id, as the toolkit's strict '<'
        if row[j] < threshold:
            out[i] = j
            free[j] = False
    return out


def match_status(errors: np.ndarray, visible: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """:func:`greedy_match` at every threshold, as detection status.

    Args:
        errors: (n_est, n_gt) normalized errors of one object's estimates in one image
            (rows in decreasing score) against its GT instances (increasing id).
        visible: (n_gt,) bool, visib_fract >= VISIB_GT_MIN.
        thresholds: (n_th,) thresholds of correctness.

    Returns:
        (n_th, n_est) int8: 1 matched to a visible GT (true positive), -1 matched to a
        less visible one (ignored), 0 unmatched (false positive).
    """
    n_est, n_gt = errors.shape
    out = np.zeros((len(thresholds), n_est), np.int8)
    if n_gt == 1:  # the first estimate below the threshold takes the one GT
        ok = errors[None, :, 0] < thresholds[:, None]
        hit = np.flatnonzero(ok.any(1))
        out[hit, ok[hit].argmax(1)] = 1 if visible[0] else -1
        return out
    for k, th in enumerate(thresholds.tolist()):
        col = greedy_match(errors, th)
        hit = col >= 0
        out[k, hit] = np.where(visible[col[hit]], 1, -1)
    return out


def detection_ap(scores: np.ndarray, status: np.ndarray, n_targets: int) -> float:
    """AP of one object at one threshold (bop_toolkit ``score.calc_pose_detection_scores``).

    Args:
        scores: (n,) confidence scores of the object's estimates, in the toolkit's order
            (scene, image, decreasing score).
        status: (n,) int8: 1 true positive, 0 false positive, -1 ignored (matched to a GT
            visible less than VISIB_GT_MIN).
        n_targets: GT instances of the object with visib_fract >= VISIB_GT_MIN (> 0).

    Returns:
        AP in [0, 1].
    """
    keep = status >= 0
    order = np.argsort(-scores[keep], kind="stable")
    tp = status[keep][order] == 1
    tp_c = np.cumsum(tp)
    fp_c = np.cumsum(~tp)
    recalls = tp_c / float(n_targets)
    precisions = tp_c / (tp_c + fp_c)
    return average_precision(recalls, precisions)


@dataclass
class _Group:
    """The estimates of one object in one image: their errors against its GT instances."""

    errors: np.ndarray  # (n_est, n_gt) raw errors (mm or px) of one error type, rows in decreasing score
    visible: np.ndarray  # (n_gt,) bool: visib_fract >= VISIB_GT_MIN
    first: int  # index of the group's first estimate in its object's list


def _groups(records: Iterable[dict]) -> list[tuple[int, int, list[dict]]]:
    """Error records of one scene grouped by (image, object), in record order."""
    out: dict[tuple[int, int], list[dict]] = {}
    for r in records:
        out.setdefault((r["im_id"], r["obj_id"]), []).append(r)
    return [(im, o, rs) for (im, o), rs in out.items()]


def _per_image_field(path: Path, im_ids: Iterable[int], key: str, missing: str, scene_id: int
                     ) -> dict[int, list]:
    """One field of every GT instance of some images of ``scene_gt.json`` (``obj_id``, int
    >= 1) or ``scene_gt_info.json`` (``visib_fract``, in [0, 1]), read and checked alone: the
    rest of scene_gt.json is read and checked where the errors are computed
    (:func:`evaluation.bop19.scene_errors`), and BOP24 uses nothing else of scene_gt_info.

    Returns:
        ``{im_id: [value per GT instance]}`` for ``im_ids``.
    """
    data = load_json(path)
    if not isinstance(data, dict):
        raise FormatError(path, None, "expected a JSON object keyed by image id")
    by_im = {int_key(k, path): v for k, v in data.items()}
    out = {}
    for im in im_ids:
        if im not in by_im:
            raise FormatError(path, str(im), missing.format(s=scene_id))
        lst = by_im[im]
        if not isinstance(lst, list):
            raise FormatError(path, str(im), "expected a list of GT instances")
        vals = []
        for k, e in enumerate(lst):
            f = f"{im}[{k}]"
            if key == "obj_id":
                vals.append(as_int(require(e, key, path, f), path, f"{f}.{key}", minimum=1))
            else:
                v = as_float(require(e, key, path, f), path, f"{f}.{key}")
                if not 0.0 <= v <= 1.0:
                    raise FormatError(path, f"{f}.{key}", f"must be in [0, 1], got {v}")
                vals.append(v)
        out[im] = vals
    return out


def evaluate(dataset: str | Path, results: str | Path | list[bop.Estimate], split: str = "test",
             metrics: Iterable[str] = ("bop24",), targets_file: str | Path | None = None, workers: int = 1,
             scheduler: str | None = None, cache_dir: str | Path | None = None,
             progress: Callable[[int, int], None] | None = None,
             max_per_image: int | None | str = "toolkit") -> bop19.Scores:
    """BOP24 6D-detection mAP of a results file (see the module docstring for each step).

    Args:
        dataset: dataset folder (models_eval/ or models/, SPLIT/ with scene_gt.json,
            scene_gt_info.json and scene_camera.json, the targets file).
        results: a BOP19-format results file (.csv/.json) or a list of Estimates (R (3, 3),
            t (3,) mm).
        split: split folder, e.g. ``test``.
        metrics: names from METRICS: ``bop24`` (MSSD, MSSD_mm and MSPD), ``bop24_mssd``,
            ``bop24_mspd``, ``bop25_mm``.
        targets_file: default ``bop.targets_path(dataset, split, protocol="bop24")``.
        workers: processes over scenes; scheduler: a Dask scheduler address (tcp://HOST:PORT)
            to distribute the scenes instead.
        cache_dir: per-scene error caches (shared with BOP19's layout; resumable).
        progress: progress(done, total) after each scene.
        max_per_image: estimates kept per image: "toolkit" (100, 200 for XYZ-IBD, as
            bop_toolkit), an int, or None for all.

    Returns:
        Scores: ``scores`` with the keys of the module docstring (mAPs in [0, 1]);
        ``per_object`` {obj_id: the same mAP names}; ``n_targets`` the GT instances with
        visib_fract >= 0.1 in the target images; ``n_estimates`` the estimates of the file;
        ``warnings`` what was ignored.

    Raises:
        FormatError: a malformed or inconsistent input file (targets, results, scene_gt,
            scene_gt_info, models_info), naming the file and the field.
    """
    metrics = tuple(metrics)
    for m in metrics:
        if m not in METRICS:
            raise ValueError(f"unknown BOP24 metric {m!r} (choose from {', '.join(METRICS)})")
    curves = tuple(dict.fromkeys(c for m in metrics for c in METRIC_CURVES[m]))
    error_types = tuple(dict.fromkeys(CURVES[c].error_type for c in curves))
    dataset = Path(dataset)
    results_path = None if isinstance(results, list) else Path(results)
    all_ests = results if isinstance(results, list) else bop.read_results(results)
    models_dir = bop.models_dir(dataset, eval_models=True)
    infos = bop.read_models_info(models_dir / "models_info.json")
    for i, e in enumerate(all_ests):
        if e.obj_id not in infos:
            raise FormatError(results_path or Path("results"), f"row {i + 1}.obj_id",
                              f"unknown object id {e.obj_id} (models: {sorted(infos)})")
    tfile = Path(targets_file) if targets_file else bop.targets_path(dataset, split, protocol="bop24")
    images = bop.read_targets_bop24(tfile, obj_ids=infos)
    if not images:
        raise FormatError(tfile, None, "no target images")
    cap = max_estimates_per_image(dataset) if max_per_image == "toolkit" else max_per_image
    ests = cap_estimates(all_ests, cap)  # type: ignore[arg-type]
    warnings: list[str] = []
    if len(ests) < len(all_ests):
        warnings.append(f"{len(all_ests) - len(ests)} estimates beyond the {cap} of highest score in their image: "
                        "ignored (bop_toolkit's max_num_estimates_per_image)")

    # GT, visibility and cameras of the target images (eval_calc_errors.py / eval_calc_scores.py)
    scene_order = list(dict.fromkeys(t.scene_id for t in images))
    ims_of: dict[int, list[int]] = defaultdict(list)
    for t in images:
        ims_of[t.scene_id].append(t.im_id)
    gt_objs: dict[tuple[int, int], list[int]] = {}  # (scene, image) -> GT object ids, first appearance
    visib: dict[int, dict[int, list[float]]] = {}
    gt_ids: dict[tuple[int, int, int], list[int]] = {}  # (scene, image, object) -> its GT ids
    n_targets: dict[int, int] = defaultdict(int)
    for s in scene_order:
        sdir = bop.scene_dir(dataset, split, s)
        gt_p, info_p = sdir / "scene_gt.json", sdir / "scene_gt_info.json"
        if not info_p.is_file():
            raise FormatError(info_p, None, "file not found: BOP24 needs the visib_fract of every GT instance "
                                            "(datagen gtinfo computes it)")
        gt = _per_image_field(gt_p, ims_of[s], "obj_id", "target image (scene {s}) has no ground truth", s)
        info = _per_image_field(info_p, ims_of[s], "visib_fract", "target image (scene {s}) has no GT info", s)
        visib[s] = {}
        for im in ims_of[s]:
            if len(info[im]) != len(gt[im]):
                raise FormatError(info_p, str(im), f"expected {len(gt[im])} entries, one per GT instance of "
                                                   "scene_gt.json")
            visib[s][im] = info[im]
            objs: dict[int, None] = {}
            for k, o in enumerate(gt[im]):
                if o not in infos:
                    raise FormatError(gt_p, f"{im}[{k}].obj_id", f"unknown object id {o} (models: {sorted(infos)})")
                objs[o] = None
                gt_ids.setdefault((s, im, o), []).append(k)
                if info[im][k] >= VISIB_GT_MIN:
                    n_targets[o] += 1
            gt_objs[(s, im)] = list(objs)

    by_scene_t = {s: [(im, o, 0) for im in ims_of[s] for o in gt_objs[(s, im)]] for s in scene_order}
    by_scene_e: dict[int, list[bop.Estimate]] = defaultdict(list)
    not_target = absent = 0
    target_ims = set(gt_objs)
    for e in ests:
        key = (e.scene_id, e.im_id)
        if key not in target_ims:
            not_target += 1
        elif (e.scene_id, e.im_id, e.obj_id) not in gt_ids:
            absent += 1
        else:
            by_scene_e[e.scene_id].append(e)
    if not_target:
        warnings.append(f"{not_target} estimates are for images that are not targets: ignored")
    if absent:
        warnings.append(f"{absent} estimates are of objects with no GT in their image: ignored, as bop_toolkit "
                        "does (no error is computed for them, so they are not false positives either)")

    # errors: bop19's per-scene machinery, all estimates against all GT of their object
    dummy = bop19.Config(metrics=("mssd",))
    sig = {}
    for et in error_types:
        base = bop19._signature(results_path, all_ests, et, dummy, dataset, split, by_scene_t)
        sig[et] = hashlib.sha256(f"{base}|bop24|cap={cap}".encode()).hexdigest()[:16]
    width = bop.image_size(dataset, split, images[0].scene_id, images[0].im_id)[0]
    errs = bop19.compute_errors(dataset, split, models_dir, by_scene_t, by_scene_e, error_types, sig, cache_dir,
                                workers, scheduler, progress, im_width=width)

    # the estimates of each object in the toolkit's order (scene, image, decreasing score), grouped by image
    diam = {i: float(inf.diameter) for i, inf in infos.items()}
    obj_scores: dict[int, list[float]] = defaultdict(list)
    obj_groups: dict[str, dict[int, list[_Group]]] = {et: defaultdict(list) for et in error_types}
    for et in error_types:
        count: dict[int, int] = defaultdict(int)
        for s in scene_order:
            for im, o, recs in _groups(errs.get(s, {}).get(et, [])):
                ids = gt_ids[(s, im, o)]
                m = np.array([[r["errors"][k] if k in r["errors"] else r["errors"][str(k)] for k in ids]
                              for r in recs], np.float64).reshape(len(recs), len(ids))
                vis = np.array([visib[s][im][k] >= VISIB_GT_MIN for k in ids])
                obj_groups[et][o].append(_Group(m, vis, count[o]))
                count[o] += len(recs)
                if et == error_types[0]:
                    obj_scores[o] += [float(r["score"]) for r in recs]

    skipped = sorted(o for o in obj_scores if n_targets[o] == 0)
    if skipped:
        warnings.append(f"objects {skipped} have estimates but no GT with visib_fract >= {VISIB_GT_MIN} in the "
                        "target images: skipped, as bop_toolkit does")
    objects = sorted(o for o in n_targets if n_targets[o] > 0)
    if not objects:
        raise FormatError(tfile, None, f"no GT instance with visib_fract >= {VISIB_GT_MIN} in the target images: "
                                       "nothing to score")
    out = bop19.Scores()
    per_curve: dict[str, dict[int, float]] = {}
    for c in curves:
        cv = CURVES[c]
        per_obj = {}
        for o in objects:
            scores = np.array(obj_scores.get(o, []), np.float64)
            groups = obj_groups[cv.error_type].get(o, [])
            if cv.normalize == "diameter":  # eval_calc_scores.py: e / diameter (not e * (1 / diameter))
                errors = [g.errors / diam[o] for g in groups]
            elif cv.normalize == "width":  # eval_calc_scores.py: (640 / width) * e
                errors = [(640.0 / width) * g.errors for g in groups]
            else:
                errors = [g.errors for g in groups]
            ths = cv.thresholds
            status = np.zeros((len(ths), len(scores)), np.int8)  # a false positive unless matched
            for g, e in zip(groups, errors):
                status[:, g.first:g.first + len(e)] = match_status(e, g.visible, ths)
            aps = [detection_ap(scores, status[k], n_targets[o]) for k in range(len(ths))]
            per_obj[o] = float(np.mean(aps))
        per_curve[c] = per_obj
        name = {"mssd": "bop24_mAP_mssd", "mssd_mm": "bop24_mAP_mssd_mm", "mspd": "bop24_mAP_mspd"}[c]
        out.scores[name] = float(np.mean([per_obj[o] for o in objects]))
        for o in objects:
            out.per_object.setdefault(o, {})[name] = per_obj[o]
    if "mssd" in per_curve and "mspd" in per_curve:
        out.scores["bop24_mAP"] = float(np.mean([out.scores["bop24_mAP_mssd"], out.scores["bop24_mAP_mspd"]]))
        for d in out.per_object.values():
            d["bop24_mAP"] = float(np.mean([d["bop24_mAP_mssd"], d["bop24_mAP_mspd"]]))
    if "mssd" in per_curve:
        out.scores["bop25_mAP"] = float(np.mean([out.scores["bop24_mAP_mssd"]]))
    if "mssd_mm" in per_curve:
        out.scores["bop25_mAP_mm"] = float(np.mean([out.scores["bop24_mAP_mssd_mm"]]))
    # eval_bop24_pose.py: inout.check_consistent_timings over the capped estimates: per image the time of
    # its first estimate there (the highest score), images in order of first appearance in the file
    first: dict[tuple[int, int], float] = {}
    for e in sorted(ests, key=lambda e: -e.score):
        first.setdefault((e.scene_id, e.im_id), e.time)
    times = [first[k] for k in dict.fromkeys((e.scene_id, e.im_id) for e in all_ests) if k in first]
    available = bool(times) and all(e.time >= 0 for e in ests)
    out.scores["bop24_average_time_per_image"] = float(np.mean(times)) if available else -1.0
    out.n_targets = int(sum(n_targets[o] for o in objects))
    out.n_estimates = len(all_ests)
    out.warnings = warnings
    return out

