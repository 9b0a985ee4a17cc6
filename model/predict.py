"""Inference: image -> detections -> crops -> primitives, keypoints, sigmas -> Algorithm 1
-> PnP -> the box fit -> (ICP on depth) -> BOP results CSV and the uncertainty
sidecar.

Detections come from the segmentation network (``segnet``: connected components of each
class) or from the ground truth (``gt``: the visible masks and boxes of
``scene_gt_info.json``, BOP's "given detections" mode). All crops of one object in an
image go through its network in one batch. An estimate's score is
``detection score / (1 + ||sigma_valid||)``; the time of an image is the wall time of all
its steps (the same on all its rows, as BOP19 asks). No valid axis, or a failed PnP,
means no estimate for that detection.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from evaluation.bop import (
    Estimate,
    FormatError,
    Uncertainty,
    image_path,
    list_images,
    list_scenes,
    load_model,
    model_path,
    models_dir,
    read_depth,
    read_mask,
    read_rgb,
    read_scene_camera,
    read_scene_gt,
    read_scene_gt_info,
    read_targets,
    scene_dir,
    split_dir,
    targets_path,
    uncertainty_path,
    write_results,
    write_uncertainty,
)
from evaluation.errors import hull_points
from evaluation.geometry.primitive import SIGMA_ICP, SIGMA_O, select_keypoints, solve_pnp
from prima6d_common.tmpfiles import clean_stale

from .boxfit import refine_with_box
from .config import DETECTIONS, POSE_FIT, POSE_FITS
from .crop import crop_box, crop_image, to_image
from .icp import IcpResult, ModelSurface, align_centroids, backproject, icp
from .nets import PrimA6D, SegNet, normalize
from .train import load_checkpoint, object_dir, resolve_device


@dataclass
class Detection:
    """An object instance to estimate (a 2D detection).

    Attributes:
        obj_id: object id.
        bbox: visible box (x, y, w, h), px.
        mask: (H, W) bool visible mask, None when unknown.
        score: detection score in [0, 1].
    """

    obj_id: int
    bbox: tuple[float, float, float, float]
    mask: np.ndarray | None
    score: float = 1.0


@dataclass
class PoseNet:
    """A trained per-object network with what inference needs about the object."""

    net: PrimA6D
    obj_id: int
    diameter: float
    crop_size: int
    box_scale: float
    surface: ModelSurface | None = None
    hull: np.ndarray | None = None  # (n, 3) mm convex-hull vertices, for the box fit
    sigma_o: float | None = None  # calibrated at training (model.calibrate), None if not


@dataclass
class Prediction:
    """Raw network output for one detection.

    Attributes:
        det: the detection.
        keypoints: (3, 14, 2) keypoints, image px.
        sigma: (3,) per-axis sigma.
    """

    det: Detection
    keypoints: np.ndarray
    sigma: np.ndarray


def read_run(run: str | Path, obj_ids: list[int] | None = None) -> tuple[dict, list[int]]:
    """A run folder's ``run.json`` and the objects asked for.

    Args:
        run: the run folder of ``model train``.
        obj_ids: the objects; None for all of the run's.

    Returns:
        (the run's metadata, the object ids).

    Raises:
        FileNotFoundError: not a run folder. KeyError: an object the run did not train.
    """
    meta_path = Path(run) / "run.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path}: not a training run folder (made by `model train --run`)")
    meta = json.loads(meta_path.read_text())
    ids = [int(k) for k in meta["objects"]] if obj_ids is None else obj_ids
    for o in ids:
        if str(o) not in meta["objects"]:
            raise KeyError(f"{meta_path}: object {o} was not trained in this run")
    return meta, ids


def net_from_checkpoint(ck: dict, device: torch.device | str = "cpu") -> PrimA6D:
    """The pose network of a ``model.pt`` checkpoint (:func:`model.train.load_checkpoint`),
    in eval mode on ``device``."""
    net = PrimA6D.from_config(ck["net"])
    net.load_state_dict(ck["model"])
    return net.eval().to(device)


def load_pose_nets(run: str | Path, obj_ids: list[int] | None = None, device: torch.device | str = "cpu"
                   ) -> dict[int, PoseNet]:
    """The trained pose networks of a run folder.

    Args:
        run: the run folder of ``model train``.
        obj_ids: the objects to load; None for all of the run's.
        device: torch device.

    Returns:
        ``{obj_id: PoseNet}``.
    """
    _, ids = read_run(run, obj_ids)
    nets = {}
    for o in ids:
        ck = load_checkpoint(object_dir(run, o) / "model.pt")
        net = net_from_checkpoint(ck, device)
        nets[o] = PoseNet(net, o, float(ck["diameter"]), int(ck["crop_size"]), float(ck["box_scale"]),
                          sigma_o=ck.get("sigma_o"))
    return nets


def load_segnet(run: str | Path, device: torch.device | str = "cpu") -> tuple[SegNet, dict]:
    """The run's segmentation network and its settings.

    Args:
        run: the run folder of ``model train``.
        device: torch device.

    Returns:
        The network (eval mode) and its settings (obj_ids, width, height, min_area).
    """
    ck = load_checkpoint(Path(run) / "segnet" / "model.pt")
    net = SegNet(n_classes=len(ck["obj_ids"]) + 1, width=ck["net_width"])
    net.load_state_dict(ck["model"])
    return net.eval().to(device), ck


@torch.no_grad()
def segment(net: SegNet, settings: dict, rgb: np.ndarray, device: torch.device | str = "cpu",
            max_per_object: dict[int, int] | None = None) -> list[Detection]:
    """Detections from the segmentation network: every connected component of a class with at
    least ``min_area`` px, scored by its mean class probability.

    Args:
        net: the segmentation network.
        settings: its settings (:func:`load_segnet`).
        rgb: (H, W, 3) uint8 image.
        device: torch device.
        max_per_object: at most ``max_per_object[o]`` detections (highest scores) of
            object o; None for no limit.

    Returns:
        The detections (box, mask and score).
    """
    H, W = rgb.shape[:2]
    x = cv2.resize(rgb, (settings["width"], settings["height"]), interpolation=cv2.INTER_AREA)
    t = normalize(torch.from_numpy(x).permute(2, 0, 1)[None].float().div(255).to(device))
    prob = torch.softmax(net(t), 1)[0].cpu().numpy()
    prob = np.stack([cv2.resize(p, (W, H), interpolation=cv2.INTER_LINEAR) for p in prob])
    labels = prob.argmax(0)
    out: list[Detection] = []
    for c, obj_id in enumerate(settings["obj_ids"], start=1):
        n, comp, stats, _ = cv2.connectedComponentsWithStats((labels == c).astype(np.uint8), connectivity=8)
        dets = []
        for k in range(1, n):
            x0, y0, w, h, area = stats[k]
            if area < settings["min_area"]:
                continue
            m = comp == k
            # OpenCV's width counts the columns; BOP's box is x_max - x_min
            dets.append(Detection(obj_id, (float(x0), float(y0), float(w - 1), float(h - 1)), m,
                                  float(prob[c][m].mean())))
        dets.sort(key=lambda d: -d.score)
        if max_per_object is not None:
            dets = dets[: max_per_object.get(obj_id, 0)]
        out += dets
    return out


def gt_detections(scene: Path, im_id: int, gts: list, infos: list, obj_ids: set[int],
                  max_per_object: dict[int, int] | None = None, masks: bool = True) -> list[Detection]:
    """Detections from the ground truth: each visible instance's box and its visible mask.

    Args:
        scene: the scene folder.
        im_id: image id.
        gts: the image's GT poses (scene_gt order).
        infos: their scene_gt_info records.
        obj_ids: the objects to keep.
        max_per_object: at most ``max_per_object[o]`` instances of object o; None for all.
        masks: read the visible masks (else ``mask`` is None).

    Returns:
        The detections, score 1.
    """
    out, count = [], {}
    for gt_id, (gt, inf) in enumerate(zip(gts, infos, strict=True)):
        if gt.obj_id not in obj_ids or inf.px_count_visib == 0:
            continue
        if max_per_object is not None and count.get(gt.obj_id, 0) >= max_per_object.get(gt.obj_id, 0):
            continue
        count[gt.obj_id] = count.get(gt.obj_id, 0) + 1
        m = image_path(scene, "mask_visib", im_id, gt_id)
        out.append(Detection(gt.obj_id, tuple(float(v) for v in inf.bbox_visib),
                             read_mask(m) if masks and m.is_file() else None))
    return out


@torch.no_grad()
def infer(nets: dict[int, PoseNet], rgb: np.ndarray, dets: list[Detection], device: torch.device | str = "cpu"
          ) -> list[Prediction]:
    """Run the pose networks on the detections of one image, one batch per object.

    Args:
        nets: pose networks by object id.
        rgb: (H, W, 3) uint8 image.
        dets: the image's detections (each object must have a network).
        device: torch device.

    Returns:
        One prediction per detection, grouped by object: keypoints (3, 14, 2) image px
        and sigma (3,).
    """
    preds: list[Prediction] = []
    by_obj: dict[int, list[Detection]] = {}
    for d in dets:
        by_obj.setdefault(d.obj_id, []).append(d)
    for o, ds in by_obj.items():
        pn = nets[o]
        boxes = [crop_box(d.bbox, pn.box_scale) for d in ds]
        crops = np.stack([crop_image(rgb, b, pn.crop_size) for b in boxes])
        x = normalize(torch.from_numpy(crops).permute(0, 3, 1, 2).float().div(255).to(device))
        out = pn.net(x)
        kp = out["keypoints"].cpu().numpy().astype(np.float64)
        sig = out["log_sigma"].exp().cpu().numpy().astype(np.float64)
        for d, b, k, s in zip(ds, boxes, kp, sig, strict=True):
            preds.append(Prediction(d, to_image(k, b, pn.crop_size), s))
    return preds


def estimate(pred: Prediction, pn: PoseNet, K: np.ndarray, sigma_o: float, depth: np.ndarray | None = None,
             sigma_icp: float | None = None, image_size: tuple[int, int] | None = None
             ) -> tuple[np.ndarray, np.ndarray, float, bool] | None:
    """Algorithm 1, PnP, the box fit and, optionally, ICP on depth.

    The box fit (:func:`model.boxfit.refine_with_box`: the pose that fits the keypoints and
    fills the detection's box) replaces PnP's pose when ``pn.hull`` and ``image_size`` are
    given, the box has three edges inside the image and ICP does not refine the pose (ICP
    starts from PnP's pose: from the box fit's, RGB-D AR fell, docs/model.md "The box fit").

    ICP runs when ``sigma_icp`` is set, ``depth`` and the detection's mask exist and
    ||sigma_valid|| < sigma_icp: from the PnP pose, else (no match within its gate of a
    quarter diameter) from the PnP rotation with the depth centroid's translation.

    Args:
        pred: the network output for one detection.
        pn: the object's network and model data.
        K: (3, 3) intrinsic matrix, px.
        sigma_o: validity threshold of an axis.
        depth: (H, W) depth image, mm, or None.
        sigma_icp: ICP threshold on ||sigma_valid||; None for no ICP.
        image_size: (width, height) px of the image, for the box fit.

    Returns:
        (R (3, 3), t (3,) mm, ||sigma_valid||, refined), or None when no axis is valid or
        PnP fails.
    """
    sel = select_keypoints(pred.keypoints, pred.sigma, sigma_o, pn.diameter)
    if sel is None:
        return None
    pose = solve_pnp(sel[0], sel[1], K)
    if pose is None:
        return None
    R, t = pose
    valid = pred.sigma < sigma_o
    norm = float(np.linalg.norm(pred.sigma[valid]))
    refined = False
    if sigma_icp is not None and depth is not None and pred.det.mask is not None and norm < sigma_icp:
        obs = backproject(depth, K, pred.det.mask)
        if len(obs) >= 30 and pn.surface is not None:
            gate = 0.25 * pn.diameter

            def fits(res: IcpResult) -> bool:
                return bool(np.isfinite(res.rmse) and res.inlier_fraction > 0.3)

            res = icp(obs, pn.surface, R, t, max_distance=gate)
            if not fits(res):  # the PnP translation is beyond the gate: start from the depth centroid
                res = icp(obs, pn.surface, R, align_centroids(obs, pn.surface, R, t), max_distance=gate)
            if fits(res):
                R, t, refined = res.R, res.t, True
    if not refined and pn.hull is not None and image_size is not None:
        boxed = refine_with_box(R, t, sel[0], sel[1], K, pn.hull, pred.det.bbox, image_size)
        R, t = (R, t) if boxed is None else boxed
    return R, t, norm, refined


def _targets(dataset: Path, split: str) -> dict[tuple[int, int], dict[int, int]] | None:
    path = targets_path(dataset, split)
    if not path.is_file():
        return None
    out: dict[tuple[int, int], dict[int, int]] = {}
    for t in read_targets(path):
        out.setdefault((t.scene_id, t.im_id), {})[t.obj_id] = t.inst_count
    return out


def predict(dataset: str | Path, split: str, run: str | Path, out: str | Path, detections: str = DETECTIONS,
            sigma_o: float | None = None, use_icp: bool = False, sigma_icp: float = SIGMA_ICP, device: str = "auto",
            obj_ids: list[int] | None = None, scene_ids: list[int] | None = None,
            progress: Callable[[int, int], None] | None = None, fit: str = POSE_FIT) -> dict[str, float]:
    """Estimate the poses in a split and write ``out`` (BOP CSV) and its uncertainty sidecar.

    Images: those of ``{split}_targets_bop19.json`` when the dataset has it (objects and
    instance counts from the targets), else every image of the split.

    Args:
        dataset: dataset folder.
        split: the split.
        run: the run folder of ``model train``.
        out: the results file to write.
        detections: ``segnet`` (the run's segmentation network; the default, as in
            ``model predict``, since test images have no ground truth) or ``gt`` (boxes and
            masks from the ground truth's visible masks, to score the pose alone).
        sigma_o: validity threshold of an axis; None for each object's calibrated
            threshold (stored with its weights), else SIGMA_O (0.4).
        use_icp: refine with ICP on the depth images.
        sigma_icp: ICP only below this ||sigma_valid||.
        device: torch device, or ``auto``.
        obj_ids: the objects to estimate; None for all of the run's.
        scene_ids: the scenes; None for all.
        progress: progress(done, total), called per image.
        fit: ``box`` (PnP, then the pose that fits the keypoints and fills the detection's
            box: :func:`model.boxfit.refine_with_box`) or ``pnp`` (PnP alone, as the paper).

    Returns:
        A summary: images, detections, estimates, refined, crops per second of the
        networks, the sigma_o used per object.
    """
    dataset, out = Path(dataset), Path(out)
    clean_stale(out.parent)  # temporaries of a killed earlier run
    if detections not in ("gt", "segnet"):
        raise ValueError(f"--detections must be gt or segnet, got {detections!r}")
    if fit not in POSE_FITS:
        raise ValueError(f"--fit must be one of {', '.join(POSE_FITS)}, got {fit!r}")
    dev = resolve_device(device)
    nets = load_pose_nets(run, obj_ids, dev)
    thresholds = {o: sigma_o if sigma_o is not None else (pn.sigma_o if pn.sigma_o is not None else SIGMA_O)
                  for o, pn in nets.items()}
    if use_icp or fit == "box":
        mdir = models_dir(dataset)
        for o, pn in nets.items():
            mesh = load_model(model_path(mdir, o))
            pn.surface = ModelSurface.from_mesh(mesh) if use_icp else None
            pn.hull = hull_points(np.asarray(mesh.vertices, np.float64)) if fit == "box" else None
    seg = load_segnet(run, dev) if detections == "segnet" else None
    targets = _targets(dataset, split)
    split_dir(dataset, split)
    jobs: list[tuple[Path, int, int]] = []
    for sid in scene_ids if scene_ids is not None else list_scenes(dataset, split):
        sdir = scene_dir(dataset, split, sid)
        for im in list_images(sdir):
            if targets is None or (sid, im) in targets:
                jobs.append((sdir, sid, im))
    ests: list[Estimate] = []
    uncs: list[Uncertainty] = []
    n_det = n_refined = 0
    net_time, n_crops = 0.0, 0
    cache: dict[Path, tuple] = {}
    for k, (sdir, sid, im) in enumerate(jobs):
        if sdir not in cache:
            cache = {sdir: (read_scene_camera(sdir / "scene_camera.json"),
                            read_scene_gt(sdir / "scene_gt.json") if detections == "gt" else None,
                            read_scene_gt_info(sdir / "scene_gt_info.json") if detections == "gt" else None)}
        cams, gts, infos = cache[sdir]
        cam = cams[im]
        want = targets.get((sid, im)) if targets is not None else None
        t0 = time.perf_counter()
        rgb = read_rgb(image_path(sdir, "rgb", im))
        if detections == "gt":
            if im not in gts or im not in infos:
                raise FormatError(sdir / "scene_gt.json", str(im), "no ground truth for --detections gt")
            dets = gt_detections(sdir, im, gts[im], infos[im], set(nets), want, masks=use_icp)
        else:
            dets = [d for d in segment(seg[0], seg[1], rgb, dev, want) if d.obj_id in nets]
        n_det += len(dets)
        depth = None
        if use_icp:
            dp = image_path(sdir, "depth", im)
            if dp.is_file():
                if cam.depth_scale is None:
                    raise FormatError(sdir / "scene_camera.json", f"{im}.depth_scale", "missing (needed for ICP)")
                depth = read_depth(dp, cam.depth_scale)
        tn = time.perf_counter()
        preds = infer(nets, rgb, dets, dev)
        net_time += time.perf_counter() - tn
        n_crops += len(dets)
        rows = []
        for p in preds:
            pn = nets[p.det.obj_id]
            r = estimate(p, pn, cam.K, thresholds[p.det.obj_id], depth, sigma_icp if use_icp else None,
                         (rgb.shape[1], rgb.shape[0]))
            if r is None:
                continue
            R, t, norm, refined = r
            n_refined += refined
            rows.append((p, R, t, norm, refined))
        dt = time.perf_counter() - t0
        for p, R, t, norm, refined in rows:
            valid = p.sigma < thresholds[p.det.obj_id]
            ests.append(Estimate(sid, im, p.det.obj_id, p.det.score / (1.0 + norm), R, t, dt))
            uncs.append(Uncertainty(sid, im, p.det.obj_id, p.sigma, valid, norm, p.keypoints, refined))
        if progress:
            progress(k + 1, len(jobs))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_results(out, ests)
    write_uncertainty(uncertainty_path(out), out.name, uncs)
    return {"images": len(jobs), "detections": n_det, "estimates": len(ests), "refined": n_refined,
            "crops_per_s": n_crops / net_time if net_time > 0 else math.nan, "sigma_o": thresholds}
