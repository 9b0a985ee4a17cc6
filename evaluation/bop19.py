"""The BOP19 evaluation protocol and the paper's other metrics, as bop_toolkit does them.

Protocol (bop_toolkit ``eval_calc_errors.py``, ``eval_calc_scores.py``,
``pose_matching.py``, ``score.py``; BOP Challenge 2019):

1. Targets come from ``test_targets_bop19.json``. For each target (image, object),
   the estimates of that object in that image are sorted by decreasing score (stable,
   file order breaks ties) and the top ``inst_count`` are kept (n_top = -1).
2. Each kept estimate gets an error against every GT instance of its object in the
   image, computed on the eval models (``models_eval``): VSD (delta 15 mm, 5 for
   ITODD; taus 0.05..0.50 x diameter), MSSD (mm, divided by the diameter for
   matching), MSPD (px, times 640 / image width).
3. Valid GT (visib_gt_min = -1): for each target, the ``inst_count`` GT instances of
   its object with the highest ``visib_fract`` (scene_gt_info.json).
4. For each threshold (and each VSD tau) separately: estimates are matched greedily in
   order of decreasing score to the unmatched valid GT with the lowest error, if that
   error is below the threshold (strictly). Recall = matched valid GT / valid GT,
   pooled over all targets. AR_vsd is the mean over the 10 x 10 (tau, threshold)
   pairs, AR_mssd over thresholds 0.05..0.50, AR_mspd over 5..50 px; AR is their mean.

Other metrics on the same machinery: ADD(-S) accuracy at 0.1 x diameter, the YCB-Video
AUC of ADD-S and ADD(-S) (errors of the matched estimate per valid GT, missing = inf;
see ``errors.auc_adds``) and the e_VSD recall of Sundermeyer et al. (VSD with delta
15 mm, tau 20 mm, step cost; correct if < 0.3; only GT with visib_fract > 0.1).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import bop
from . import errors as E
from .bop.validate import FormatError
from .geometry.symmetry import symmetry_transforms

VSD_TAUS = np.arange(0.05, 0.51, 0.05)  # the exact float values of bop_toolkit
VSD_THS = np.arange(0.05, 0.51, 0.05)
MSSD_THS = np.arange(0.05, 0.51, 0.05)
MSPD_THS = np.arange(5, 51, 5)
VSD_DELTAS = {"itodd": 5.0}  # mm; 15 for every other dataset
VSD_DELTA_DEFAULT = 15.0
EVSD_TAU_MM, EVSD_TH, EVSD_VISIB = 20.0, 0.3, 0.1
ADD_TH = 0.1
#: PoseCNN's symmetric YCB-Video objects (bowl, wood block, large and extra large clamp, foam brick).
POSECNN_SYMMETRIC_YCBV = (13, 16, 19, 20, 21)

METRICS = ("bop", "vsd", "mssd", "mspd", "add", "auc", "evsd")


@dataclass
class Scores:
    """Scores of one results file. Recalls in [0, 1]; ``None`` where not computed.

    per_object / per_scene map ids to ``{score name: value}`` with the same names.
    """

    scores: dict[str, float] = field(default_factory=dict)
    per_object: dict[int, dict[str, float]] = field(default_factory=dict)
    per_scene: dict[int, dict[str, float]] = field(default_factory=dict)
    n_targets: int = 0
    n_estimates: int = 0
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        """``scores.json`` content (BOP key names at the top level)."""
        out = dict(self.scores)
        out["per_object"] = {str(k): v for k, v in sorted(self.per_object.items())}
        out["per_scene"] = {str(k): v for k, v in sorted(self.per_scene.items())}
        out["targets_count"] = self.n_targets
        out["estimates_count"] = self.n_estimates
        out["warnings"] = self.warnings
        return out


@dataclass(frozen=True)
class Config:
    """What to compute. error types are derived from ``metrics``."""

    metrics: tuple[str, ...] = ("bop",)
    symmetric: str = "bop"  # which objects use ADD-S in ADD(-S): "bop" (any symmetry) or "posecnn"

    @property
    def error_types(self) -> tuple[str, ...]:
        need: list[str] = []
        for m in self.metrics:
            need += {"bop": ["vsd", "mssd", "mspd"], "vsd": ["vsd"], "mssd": ["mssd"], "mspd": ["mspd"],
                     "add": ["ad"], "auc": ["adds", "ad"], "evsd": ["evsd"]}[m]
        return tuple(dict.fromkeys(need))


def parse_metrics(spec: str) -> tuple[str, ...]:
    """Parse a metric specification.

    Args:
        spec: ``bop``, ``all`` or a comma-separated list of METRICS.

    Returns:
        The metric names.
    """
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if names == ["all"]:
        return METRICS[:1] + METRICS[4:]
    bad = [n for n in names if n not in METRICS]
    if bad or not names:
        raise ValueError(f"unknown metric(s) {bad or spec!r}: choose from {', '.join(METRICS)} or all")
    return tuple(names)


# --- per-scene inputs and errors ---------------------------------------------------------------


@dataclass
class _Models:
    """Eval models of a dataset, loaded once per process."""

    root: Path
    infos: dict[int, bop.ModelInfo]
    pts: dict[int, np.ndarray] = field(default_factory=dict)  # for the errors: bop_toolkit's precision
    mesh_pts: dict[int, np.ndarray] = field(default_factory=dict)  # for the renderer (VSD): the mesh's
    hull: dict[int, np.ndarray] = field(default_factory=dict)
    faces: dict[int, np.ndarray] = field(default_factory=dict)
    syms: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def load(self, obj_id: int) -> None:
        """Points (at bop_toolkit's precision, :func:`evaluation.bop.read_ply_vertices`), hull
        and symmetries; the mesh itself only when the PLY layout needs the full reader."""
        if obj_id in self.pts:
            return
        path = bop.model_path(self.root, obj_id)
        exact = bop.read_ply_vertices(path) if path.is_file() else None
        if exact is None or not len(exact) or not np.all(np.isfinite(exact)):
            self.load_mesh(obj_id)  # FormatError for a bad file
            exact = self.mesh_pts[obj_id]
        self.pts[obj_id] = exact
        self.hull[obj_id] = E.hull_points(self.pts[obj_id])
        self.syms[obj_id] = symmetry_transforms(self.infos[obj_id])

    def load_mesh(self, obj_id: int) -> None:
        """Vertices and faces of the mesh, for the renderer (VSD)."""
        if obj_id in self.faces:
            return
        mesh = bop.load_model(bop.model_path(self.root, obj_id))
        self.mesh_pts[obj_id] = np.asarray(mesh.vertices, np.float64)
        self.faces[obj_id] = np.asarray(mesh.faces)


_PROCESS_STATE: dict[str, object] = {}


def _models(models_dir: Path) -> _Models:
    key = f"models:{models_dir}"
    if key not in _PROCESS_STATE:
        _PROCESS_STATE[key] = _Models(models_dir, bop.read_models_info(models_dir / "models_info.json"))
    return _PROCESS_STATE[key]  # type: ignore[return-value]


def _renderer(width: int, height: int):
    # exact, and faster than OpenGL on a CPU (benchmarks/render_speed.py)
    from .raster import CpuRenderer

    key = f"renderer:{width}x{height}"
    if key not in _PROCESS_STATE:
        _PROCESS_STATE[key] = CpuRenderer(width, height)
    return _PROCESS_STATE[key]


@dataclass(frozen=True)
class SceneTask:
    """Everything a worker needs to compute the errors of one scene (picklable)."""

    dataset: str
    split: str
    scene_id: int
    models_dir: str
    targets: tuple[tuple[int, int, int], ...]  # (im_id, obj_id, inst_count); inst_count 0 = all estimates
    estimates: tuple[bop.Estimate, ...]
    error_types: tuple[str, ...]
    symmetric_ids: tuple[int, ...]
    vsd_delta: float
    im_width: int


def scene_errors(task: SceneTask) -> dict[str, list[dict]]:
    """Errors of the kept estimates of one scene, per error type.

    Kept: for each target (im_id, obj_id, inst_count), the inst_count estimates of highest
    score, or all of them when inst_count is 0 (bop_toolkit's n_top = 0, BOP24).

    Args:
        task: the scene's targets, estimates, models and settings.

    Returns:
        ``{error type: [{"im_id", "obj_id", "est_id", "score", "errors": {gt_id: [values]}}]}``
        (bop_toolkit's error-file records; est_id indexes the estimates of (image, object)
        in file order).
    """
    sdir = bop.scene_dir(task.dataset, task.split, task.scene_id)
    scene_gt = bop.read_scene_gt(sdir / "scene_gt.json")
    cams = bop.read_scene_camera(sdir / "scene_camera.json")
    models = _models(Path(task.models_dir))
    by_im_obj: dict[tuple[int, int], list[bop.Estimate]] = defaultdict(list)
    for e in task.estimates:
        by_im_obj[(e.im_id, e.obj_id)].append(e)
    out: dict[str, list[dict]] = {et: [] for et in task.error_types}
    needs_depth = any(et in ("vsd", "evsd") for et in task.error_types)
    depths: dict[int, np.ndarray] = {}
    for im_id, obj_id, inst_count in task.targets:
        if im_id not in scene_gt or im_id not in cams:
            raise FormatError(sdir / "scene_gt.json", str(im_id), "target image has no ground truth or camera")
        ests = by_im_obj.get((im_id, obj_id), [])
        kept = sorted(enumerate(ests), key=lambda x: -x[1].score)[:inst_count or None]
        if not kept:
            continue
        models.load(obj_id)
        K = cams[im_id].K
        info = models.infos[obj_id]
        gts = [(g_id, g) for g_id, g in enumerate(scene_gt[im_id]) if g.obj_id == obj_id]
        depth = render = None
        gt_render: dict[int, tuple[np.ndarray, tuple[int, int]]] = {}
        if needs_depth:
            if im_id not in depths:
                dpath = bop.image_path(sdir, "depth", im_id)
                if not dpath.is_file():
                    raise FormatError(dpath, None, "depth image missing: VSD needs depth for every target image "
                                                   "(evaluate without vsd/bop, e.g. --metric mssd,mspd)")
                depths.clear()  # targets come image by image: keep one
                depths[im_id] = bop.read_depth(dpath, cams[im_id].depth_scale or 1.0)
            depth = depths[im_id]
            render = _renderer(depth.shape[1], depth.shape[0])
            if not render.has_model(obj_id):
                models.load_mesh(obj_id)
                render.add_model(obj_id, models.mesh_pts[obj_id], models.faces[obj_id])
        for est_id, e in kept:
            errs: dict[str, dict[int, list[float]]] = {et: {} for et in task.error_types}
            est_render = None
            for gt_id, g in gts:
                for et in task.error_types:
                    if et in ("vsd", "evsd"):
                        if et == "vsd":
                            taus, diam, radius = VSD_TAUS, info.diameter, 0.5 * info.diameter
                        else:
                            taus, diam, radius = np.array([EVSD_TAU_MM]), None, 0.5 * info.diameter
                        if not E.sphere_projections_overlap(radius, e.t, g.t):
                            errs[et][gt_id] = [1.0] * len(taus)
                            continue
                        if est_render is None:
                            est_render = render.render_depth_roi(obj_id, e.R, e.t, K)
                        if gt_id not in gt_render:
                            gt_render[gt_id] = render.render_depth_roi(obj_id, g.R, g.t, K)
                        errs[et][gt_id] = _vsd_crops(depth, est_render, gt_render[gt_id], K, task.vsd_delta,
                                                     taus, diam).tolist()
                    elif et == "mssd":
                        errs[et][gt_id] = [E.mssd(e.R, e.t, g.R, g.t, models.hull[obj_id], *models.syms[obj_id],
                                                  diameter=info.diameter, convex_hull=False)]
                    elif et == "mspd":
                        errs[et][gt_id] = [E.mspd(e.R, e.t, g.R, g.t, K, models.pts[obj_id], *models.syms[obj_id])]
                    elif et in ("ad", "adds"):
                        if np.linalg.norm(e.t - g.t) >= info.diameter:
                            errs[et][gt_id] = [math.inf]  # bop_toolkit's shortcut (spheres apart)
                        elif et == "adds" or obj_id in task.symmetric_ids:
                            errs[et][gt_id] = [float(E.adds(e.R, e.t, g.R, g.t, models.pts[obj_id]))]
                        else:
                            errs[et][gt_id] = [float(E.add(e.R, e.t, g.R, g.t, models.pts[obj_id]))]
            for et in task.error_types:
                out[et].append({"im_id": im_id, "obj_id": obj_id, "est_id": est_id, "score": e.score,
                                "errors": errs[et]})
    return out


def _vsd_crops(depth: np.ndarray, est: tuple[np.ndarray, tuple[int, int]], gt: tuple[np.ndarray, tuple[int, int]],
               K: np.ndarray, delta: float, taus: np.ndarray, diameter: float | None) -> np.ndarray:
    """VSD over the union window of the two renders (identical to the full frame)."""
    (de, (ex, ey)), (dg, (gx, gy)) = est, gt
    boxes = [(x, y, x + d.shape[1], y + d.shape[0]) for d, (x, y) in (est, gt) if d.size]
    if not boxes:
        return np.ones(len(taus))
    x0, y0 = min(b[0] for b in boxes), min(b[1] for b in boxes)
    x1, y1 = max(b[2] for b in boxes), max(b[3] for b in boxes)
    win_e = np.zeros((y1 - y0, x1 - x0), np.float32)
    win_g = np.zeros_like(win_e)
    if de.size:
        win_e[ey - y0:ey - y0 + de.shape[0], ex - x0:ex - x0 + de.shape[1]] = de
    if dg.size:
        win_g[gy - y0:gy - y0 + dg.shape[0], gx - x0:gx - x0 + dg.shape[1]] = dg
    return E.vsd(depth[y0:y1, x0:x1], win_e, win_g, K, delta, taus, diameter=diameter, offset=(x0, y0))


# --- valid GT, matching and recall ----------------------------------------------------------------


def valid_gt(scene_gt: dict[int, list[bop.GtPose]], gt_info: dict[int, list[bop.GtInfo]] | None,
             targets: Iterable[tuple[int, int, int]], visib_min: float | None = None,
             gt_info_path: Path | None = None) -> dict[int, list[bool]]:
    """Which GT instances of each image are valid (counted as targets).

    Args:
        scene_gt: per im_id, the GT poses of the scene.
        gt_info: per im_id, the ``scene_gt_info`` records, or None when the file is missing.
        targets: (im_id, obj_id, inst_count) of the scene's targets.
        visib_min: None for BOP19's -1 rule (the inst_count most visible instances of each
            target object); a number keeps the target objects' instances with
            visib_fract > visib_min.
        gt_info_path: the ``scene_gt_info`` path named in errors.

    Returns:
        Per im_id of a target, one flag per GT instance (in scene_gt order).

    Raises:
        FormatError: ``gt_info`` is None where it is needed: with ``visib_min``, or for the
            -1 rule when a target has more GT instances than inst_count.
    """
    tg: dict[int, dict[int, int]] = defaultdict(dict)
    for im_id, obj_id, n in targets:
        tg[im_id][obj_id] = n
    valid = {}
    for im_id, objs in tg.items():
        gts = scene_gt[im_id]
        if visib_min is not None:
            if gt_info is None:
                raise FormatError(gt_info_path or Path("scene_gt_info.json"), None,
                                  "file needed: this metric selects GT by visibility")
            valid[im_id] = [g.obj_id in objs and gt_info[im_id][k].visib_fract > visib_min for k, g in enumerate(gts)]
            continue
        if gt_info is None:
            counts = defaultdict(int)
            for g in gts:
                counts[g.obj_id] += 1
            if any(counts[o] > n for o, n in objs.items()):
                raise FormatError(gt_info_path or Path("scene_gt_info.json"), None,
                                  f"file needed: image {im_id} has more GT instances than inst_count, so the most "
                                  "visible ones must be chosen")
            valid[im_id] = [g.obj_id in objs for g in gts]
            continue
        order = sorted(range(len(gts)), key=lambda k: gt_info[im_id][k].visib_fract, reverse=True)
        left = dict(objs)
        v = [False] * len(gts)
        for k in order:
            o = gts[k].obj_id
            if left.get(o, 0) > 0:
                v[k] = True
                left[o] -= 1
        valid[im_id] = v
    return valid


def prepare(records: list[dict]) -> list[tuple[int, int, list[tuple[np.ndarray, np.ndarray]]]]:
    """Group error records for :func:`match` (done once, then matched at every threshold).

    Args:
        records: error records of one scene (as :func:`scene_errors` returns per type).

    Returns:
        ``(im_id, obj_id, estimates)`` per (image, object), the estimates in decreasing
        score (stable), each as (gt_ids (g,), errors (g, values)).
    """
    groups: dict[tuple[int, int], list[dict]] = defaultdict(list)
    for r in records:
        groups[(r["im_id"], r["obj_id"])].append(r)
    out = []
    for (im_id, obj_id), recs in groups.items():
        ests = []
        for r in sorted(recs, key=lambda r: -r["score"]):
            ids = np.array([int(k) for k in r["errors"]], int)
            errs = np.array([r["errors"][k] for k in r["errors"]], float).reshape(len(ids), -1)
            ests.append((ids, errs))
        out.append((im_id, obj_id, ests))
    return out


def match(records: list[dict] | list, valid: dict[int, list[bool]], value: int, threshold: float,
          scale: Callable[[int], float] = lambda obj_id: 1.0) -> dict[tuple[int, int], float]:
    """Greedy BOP matching.

    Each estimate, in decreasing score, takes the unmatched valid GT with the lowest error
    if that error is below the threshold (strictly; ties: lowest gt id).

    Args:
        records: error records of one scene, or their groups from :func:`prepare`.
        valid: per im_id, the valid-GT flags of :func:`valid_gt`.
        value: index into each error list (the VSD tau).
        threshold: correctness threshold, in the units of the scaled error.
        scale: scale(obj_id), the factor applied to errors (1 / diameter, 640 / width).

    Returns:
        ``{(im_id, gt_id): error}`` of the matched valid GT.
    """
    groups = prepare(records) if records and isinstance(records[0], dict) else records
    matched: dict[tuple[int, int], float] = {}
    for im_id, obj_id, ests in groups:
        ok = valid[im_id]
        taken: set[int] = set()
        f = scale(obj_id)
        for ids, errs in ests:
            best_gt, best = -1, threshold
            for gt_id, err in zip(ids.tolist(), (errs[:, value] * f).tolist()):
                if ok[gt_id] and gt_id not in taken and err < best:
                    best_gt, best = gt_id, err
            if best_gt >= 0:
                taken.add(best_gt)
                matched[(im_id, best_gt)] = best
    return matched


# --- the whole evaluation ----------------------------------------------------------------------


def _signature(results_path: Path | None, ests: list[bop.Estimate], et: str, cfg: Config,
               dataset: Path, split: str, targets: dict[int, list[tuple[int, int, int]]]) -> str:
    """Key of the error caches: everything a scene's errors depend on (the results, the
    dataset and split, the targets, the error type and the symmetric-object rule; v3: model
    points read at bop_toolkit's precision, so older caches are recomputed)."""
    h = hashlib.sha256()
    if results_path is not None and results_path.is_file():
        h.update(results_path.read_bytes())
    else:
        h.update(repr([(e.scene_id, e.im_id, e.obj_id, e.score, e.R.tobytes(), e.t.tobytes()) for e in ests]).encode())
    h.update(f"{et}|{cfg.symmetric}|{dataset.resolve()}|{split}|{sorted(targets.items())}|v3".encode())
    return h.hexdigest()[:16]


def evaluate(dataset: str | Path, results: str | Path | list[bop.Estimate], split: str = "test",
             metrics: Iterable[str] = ("bop",), targets_file: str | Path | None = None, workers: int = 1,
             scheduler: str | None = None, cache_dir: str | Path | None = None, symmetric: str = "bop",
             progress: Callable[[int, int], None] | None = None) -> Scores:
    """Evaluate pose estimates on a BOP dataset.

    Args:
        dataset: dataset folder (with models_eval/ or models/, SPLIT/ and the targets
            file).
        results: a BOP19 results file (.csv/.json) or a list of Estimates.
        split: the split to score.
        metrics: metric names or specs (see METRICS and :func:`parse_metrics`).
        targets_file: the targets file; None for the dataset's default.
        workers: processes over scenes.
        scheduler: a Dask scheduler address (tcp://HOST:PORT) to distribute scenes
            instead.
        cache_dir: per-scene error caches (resume); None for no caching.
        symmetric: ``"bop"`` (ADD-S for objects with any symmetry) or ``"posecnn"``
            (the YCB-V list).
        progress: progress(done, total), called after each scene.

    Returns:
        The scores (recalls in [0, 1]), overall, per object and per scene.
    """
    dataset = Path(dataset)
    results_path = None if isinstance(results, list) else Path(results)
    ests = results if isinstance(results, list) else bop.read_results(results)
    cfg = Config(metrics=tuple(metrics), symmetric=symmetric)
    models_dir = bop.models_dir(dataset, eval_models=True)
    infos = bop.read_models_info(models_dir / "models_info.json")
    tfile = Path(targets_file) if targets_file else bop.targets_path(dataset, split)
    targets = bop.read_targets(tfile)
    warnings: list[str] = []
    for i, e in enumerate(ests):
        if e.obj_id not in infos:
            raise FormatError(results_path or Path("results"), f"row {i + 1}.obj_id",
                              f"unknown object id {e.obj_id} (models: {sorted(infos)})")
    tkeys = {(t.scene_id, t.im_id, t.obj_id) for t in targets}
    ignored = sum((e.scene_id, e.im_id, e.obj_id) not in tkeys for e in ests)
    if ignored:
        warnings.append(f"{ignored} estimates are for (scene, image, object) that are not targets: ignored")
    for t in targets:
        if t.obj_id not in infos:
            raise FormatError(tfile, f"scene {t.scene_id} image {t.im_id}", f"unknown object id {t.obj_id}")
    symmetric_ids = (POSECNN_SYMMETRIC_YCBV if symmetric == "posecnn"
                     else tuple(i for i, inf in infos.items() if inf.is_symmetric))
    width = bop.image_size(dataset, split, targets[0].scene_id, targets[0].im_id)[0]  # MSPD: x 640 / width
    delta = VSD_DELTAS.get(dataset.name.split("-")[0], VSD_DELTA_DEFAULT)
    by_scene_t: dict[int, list[tuple[int, int, int]]] = defaultdict(list)
    for t in targets:
        by_scene_t[t.scene_id].append((t.im_id, t.obj_id, t.inst_count))
    by_scene_e: dict[int, list[bop.Estimate]] = defaultdict(list)
    for e in ests:
        if (e.scene_id, e.im_id, e.obj_id) in tkeys:
            by_scene_e[e.scene_id].append(e)
    sig = {et: _signature(results_path, ests, et, cfg, dataset, split, by_scene_t) for et in cfg.error_types}
    done_errs = compute_errors(dataset, split, models_dir, by_scene_t, by_scene_e, cfg.error_types, sig,
                               cache_dir, workers, scheduler, progress, symmetric_ids, delta, width)
    scores = _score(dataset, split, cfg, infos, by_scene_t, done_errs, width)
    scores.n_estimates = len(ests)
    scores.warnings = warnings
    times = {(e.scene_id, e.im_id): e.time for e in ests}
    if times and all(v >= 0 for v in times.values()):
        scores.scores["bop19_average_time_per_image"] = float(np.mean(list(times.values())))
    return scores


def compute_errors(dataset: Path, split: str, models_dir: Path, targets: dict[int, list[tuple[int, int, int]]],
                   estimates: dict[int, list[bop.Estimate]], error_types: tuple[str, ...], sig: dict[str, str],
                   cache_dir: str | Path | None = None, workers: int = 1, scheduler: str | None = None,
                   progress: Callable[[int, int], None] | None = None, symmetric_ids: tuple[int, ...] = (),
                   vsd_delta: float = VSD_DELTA_DEFAULT, im_width: int = 640) -> dict[int, dict[str, list[dict]]]:
    """Error records of every scene (:func:`scene_errors`), from the caches where they exist.

    Args:
        dataset: dataset folder.
        split: the split.
        models_dir: the models' folder (models_eval/ or models/).
        targets: per scene id, the SceneTask targets (im_id, obj_id, inst_count).
        estimates: per scene id, the estimates.
        error_types: the error types to compute.
        sig: per error type, the cache key (see ``_signature``).
        cache_dir: the per-scene caches; None for no caching.
        workers: processes over scenes.
        scheduler: a Dask scheduler address to distribute scenes instead.
        progress: progress(done, total), called after each scene.
        symmetric_ids: objects scored with ADD-S instead of ADD.
        vsd_delta: VSD visibility tolerance, mm.
        im_width: image width, px (MSPD is scaled by 640 / width).

    Returns:
        ``{scene_id: {error type: records}}``.
    """
    cache = Path(cache_dir) if cache_dir else None
    scenes = sorted(targets)
    tasks, done_errs = [], {}
    for s in scenes:
        cached = _load_cache(cache, sig, s, error_types)
        if cached is not None:
            done_errs[s] = cached
            continue
        # absolute paths: Dask workers may run in another working directory
        tasks.append(SceneTask(str(Path(dataset).resolve()), split, s, str(Path(models_dir).resolve()),
                               tuple(targets[s]), tuple(estimates.get(s, [])), error_types, symmetric_ids,
                               vsd_delta, im_width))
    n_done = len(done_errs)
    if progress:
        progress(n_done, len(scenes))
    for task, errs in _run(tasks, workers, scheduler):
        _save_cache(cache, sig, task.scene_id, errs)
        done_errs[task.scene_id] = errs
        n_done += 1
        if progress:
            progress(n_done, len(scenes))
    return done_errs


def _run(tasks: list[SceneTask], workers: int, scheduler: str | None):
    """Yield (task, errors) as scenes finish: in process, over processes, or on Dask."""
    if not tasks:
        return
    if scheduler:
        from distributed import Client, as_completed

        with Client(scheduler) as client:
            futs = {client.submit(scene_errors, t, pure=False): t for t in tasks}
            for fut in as_completed(futs):
                yield futs[fut], fut.result()
        return
    if workers <= 1 or len(tasks) == 1:
        for t in tasks:
            yield t, scene_errors(t)
        return
    import concurrent.futures as cf
    import multiprocessing as mp

    _preload(tasks)  # the forked workers inherit loaded models and renderer meshes
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futs = {pool.submit(scene_errors, t): t for t in tasks}
        for fut in cf.as_completed(futs):
            yield futs[fut], fut.result()


def _preload(tasks: list[SceneTask]) -> None:
    """Load in this process what every scene task needs (models, renderer meshes)."""
    t = tasks[0]
    models = _models(Path(t.models_dir))
    obj_ids = sorted({o for task in tasks for _, o, _ in task.targets})
    for o in obj_ids:
        models.load(o)
    if any(et in ("vsd", "evsd") for et in t.error_types):
        sdir = bop.scene_dir(t.dataset, t.split, t.scene_id)
        im_id = t.targets[0][0]
        depth = bop.read_depth(bop.image_path(sdir, "depth", im_id))
        ren = _renderer(depth.shape[1], depth.shape[0])
        for o in obj_ids:
            if not ren.has_model(o):
                models.load_mesh(o)
                ren.add_model(o, models.mesh_pts[o], models.faces[o])


def _cache_path(cache: Path, sig: str, et: str, scene_id: int) -> Path:
    return cache / f"error={et}_sig={sig}" / f"errors_{scene_id:06d}.json"


def _load_cache(cache: Path | None, sig: dict[str, str], scene_id: int, types: tuple[str, ...]) -> dict | None:
    if cache is None:
        return None
    out = {}
    for et in types:
        p = _cache_path(cache, sig[et], et, scene_id)
        if not p.is_file():
            return None
        try:
            recs = json.loads(p.read_text())
        except json.JSONDecodeError:
            return None  # a corrupt cache is recomputed
        for r in recs:  # null encodes an infinite error (JSON has no inf)
            r["errors"] = {k: [math.inf if v is None else v for v in vs] for k, vs in r["errors"].items()}
        out[et] = recs
    return out


def _save_cache(cache: Path | None, sig: dict[str, str], scene_id: int, errs: dict[str, list[dict]]) -> None:
    if cache is None:
        return
    for et, recs in errs.items():
        enc = [{**r, "errors": {str(k): [None if math.isinf(v) else v for v in vs] for k, vs in r["errors"].items()}}
               for r in recs]
        bop.write_json(_cache_path(cache, sig[et], et, scene_id), enc)


def _score(dataset: Path, split: str, cfg: Config, infos: dict[int, bop.ModelInfo],
           targets: dict[int, list[tuple[int, int, int]]], errs: dict[int, dict[str, list[dict]]],
           width: int) -> Scores:
    """Match and pool recalls over all scenes; per-object and per-scene recalls too."""
    diam = {i: inf.diameter for i, inf in infos.items()}
    # curves: name -> list of (error type, value index, threshold, scale, visib rule)
    curves: dict[str, list[tuple]] = {}
    inv_d = lambda o: 1.0 / diam[o]
    if "vsd" in cfg.error_types:
        curves["bop19_average_recall_vsd"] = [("vsd", k, th, lambda o: 1.0, None)
                                             for k in range(len(VSD_TAUS)) for th in VSD_THS]
    if "mssd" in cfg.error_types:
        curves["bop19_average_recall_mssd"] = [("mssd", 0, th, inv_d, None) for th in MSSD_THS]
    if "mspd" in cfg.error_types:
        curves["bop19_average_recall_mspd"] = [("mspd", 0, th, lambda o: 640.0 / width, None) for th in MSPD_THS]
    if "ad" in cfg.error_types and "add" in cfg.metrics:
        curves["add_s_accuracy_0.1d"] = [("ad", 0, ADD_TH, inv_d, None)]
    if "evsd" in cfg.error_types:
        curves["evsd_recall"] = [("evsd", 0, EVSD_TH, lambda o: 1.0, EVSD_VISIB)]
    # counts per (curve entry, key): key = (name,), (name, "obj", id) or (name, "scene", id)
    tp: dict[tuple, int] = defaultdict(int)
    n: dict[tuple, int] = defaultdict(int)
    auc_err: dict[str, dict[tuple, list[float]]] = {"adds": defaultdict(list), "ad": defaultdict(list)}
    for s, tlist in targets.items():
        sdir = bop.scene_dir(dataset, split, s)
        scene_gt = bop.read_scene_gt(sdir / "scene_gt.json")
        info_p = sdir / "scene_gt_info.json"
        gt_info = bop.read_scene_gt_info(info_p) if info_p.is_file() else None
        valid_cache: dict[float | None, dict[int, list[bool]]] = {}
        prepared = {et: prepare(recs) for et, recs in errs[s].items()}
        for name, entries in curves.items():
            for j, (et, k, th, scale, visib) in enumerate(entries):
                if visib not in valid_cache:
                    valid_cache[visib] = valid_gt(scene_gt, gt_info, tlist, visib, info_p)
                valid = valid_cache[visib]
                m = match(prepared[et], valid, k, th, scale)
                for im_id, vs in valid.items():
                    for gt_id, ok in enumerate(vs):
                        if not ok:
                            continue
                        o = scene_gt[im_id][gt_id].obj_id
                        hit = (im_id, gt_id) in m
                        for key in ((name,), (name, "obj", o), (name, "scene", s)):
                            tp[(j, *key)] += hit
                            n[(j, *key)] += 1
        if "auc" in cfg.metrics:
            valid = valid_cache.get(None) or valid_gt(scene_gt, gt_info, tlist, None, info_p)
            for et in ("adds", "ad"):
                m = match(prepared[et], valid, 0, math.inf)
                for im_id, vs in valid.items():
                    for gt_id, ok in enumerate(vs):
                        if ok:
                            o = scene_gt[im_id][gt_id].obj_id
                            e = m.get((im_id, gt_id), math.inf)
                            for key in ((), ("obj", o), ("scene", s)):
                                auc_err[et][key].append(e)
    def mean_recall(name: str, key: tuple) -> float:
        # bop_toolkit: the recall at each threshold (tp / targets), then np.mean over thresholds
        return float(np.mean([tp[(j, *key)] / n[(j, *key)] if n[(j, *key)] else 0.0
                              for j in range(len(curves[name]))]))

    out = Scores()
    for name in curves:
        out.scores[name] = mean_recall(name, (name,))
        for key in {k[1:] for k in n if len(k) == 4 and k[1] == name}:
            bucket = out.per_object if key[1] == "obj" else out.per_scene
            bucket.setdefault(key[2], {})[name] = mean_recall(name, key)
    for et, name in (("adds", "auc_adds"), ("ad", "auc_add_s")):
        for key, es in auc_err[et].items():
            v = E.auc_adds(np.array(es))
            if key == ():
                out.scores[name] = v
            else:
                (out.per_object if key[0] == "obj" else out.per_scene).setdefault(key[1], {})[name] = v
    parts = [out.scores.get(f"bop19_average_recall_{x}") for x in ("vsd", "mssd", "mspd")]
    if all(p is not None for p in parts):
        out.scores["bop19_average_recall"] = float(np.mean(parts))
        for bucket in (out.per_object, out.per_scene):
            for d in bucket.values():
                d["bop19_average_recall"] = float(np.mean([d[f"bop19_average_recall_{x}"] for x in ("vsd", "mssd", "mspd")]))
    if curves:
        first = next(iter(curves))
        out.n_targets = n[(0, first)]
    return out
