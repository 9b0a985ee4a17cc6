"""The validity threshold sigma_o of Algorithm 1, calibrated on held-out crops and stored
with the weights.

Why: sigma = exp(xi) is the network's estimate of the mean squared keypoint error per
coordinate in crop px (``train.kp_scale`` 1, the authors' convention), so the paper's
sigma_o = 0.4 presumes a network whose good axes err by ~0.6 px. A network trained for
an hour on a CPU errs by a few px on its good axes, and at 0.4 no axis would be valid; the
paper's *rule* (use an axis when its sigma says it is reliable) still holds on the
network's own scale. The threshold is therefore chosen where it matters, on poses:

1. ``n`` held-out crops (``train.calibrate_on``): ``online``, renders of the online source
   (:class:`model.online.OnlineCrops` with a seed training never uses, the training
   augmentation included); or ``dataset``, the GT instances of a dataset split
   (``train.calibrate_split``, default the training split), cropped as ``model predict``
   crops a GT detection (no jitter, no augmentation), at most ``n`` of them;
2. the network's keypoints and sigmas; keypoints mapped to the image;
3. for each candidate (the 5 %, 10 %, ..., 100 % quantiles of all per-axis sigmas, and
   infinity = every axis): Algorithm 1 + PnP + the box fit (``model predict``'s default)
   per crop, scored as BOP19 scores an image with one instance: the fraction of the MSSD
   thresholds (0.05..0.50 d) and of the MSPD thresholds (5..50 px x 640 / width) the pose
   passes, averaged (a crop without pose scores 0); the score of a candidate is the mean
   over the crops, the held-out (AR_mssd + AR_mspd) / 2;
4. sigma_o = the candidate with the highest score (ties: the larger one).

It also reports, per axis, Spearman's rho of sigma against the keypoint error on the same
crops (image px, the least over the object's symmetries, as ``evaluate calibration``).

Why ``dataset`` where the training crops are online renders: the path-traced training
images are then never a training crop (only background patches), and they are the test
domain of the rendered scans. Sigma levels differ between pyrender and path-traced crops
(the hex nut's median sigmas are 2-4x higher on the latter), so a threshold chosen on
pyrender renders drops most path-traced estimates (docs/model.md, "sigma_o"). With
``data.source`` dataset or mix the training split's crops are training data: name another
split.

Why that score: it is what the benchmarks report (AR without VSD, which needs depth), and
it grades every pose, where a single cut such as ADD(-S) < 0.1 d counts none of a
CPU-trained network's hex-nut poses (0 of 256) and cannot rank thresholds.

``model train`` runs this after the last epoch (``train.calibrate`` crops, 0 = off) and
writes the result into ``model.pt`` (``sigma_o``) and ``RUN/obj_OBJID/calibration.json``;
``model calibrate`` redoes it for a trained run (another split or source); ``model
predict`` uses it when ``--sigma-o`` is not given.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import torch

from evaluation import bop
from evaluation.bop19 import MSPD_THS, MSSD_THS
from evaluation.calibration import keypoint_errors, spearman
from evaluation.errors import hull_points, mspd, mssd
from evaluation.geometry.primitive import select_keypoints, solve_pnp
from evaluation.geometry.symmetry import symmetry_transforms
from prima6d_common.progress import ProgressCallback

from .boxfit import refine_with_box
from .config import CALIBRATION_SOURCES, POSE_FIT, ConfigError, DataConfig
from .crop import crop_box, crop_image, to_image
from .nets import PrimA6D, normalize

#: The seed offset of the held-out renders (training streams use seeds < this).
HELD_OUT_SEED = 987_654
BATCH = 64


def candidates(sigma: np.ndarray) -> list[float]:
    """Thresholds to try: the 5 %, ..., 100 % quantiles of ``sigma`` (any shape), a hair
    above each so that the quantile's own axis is valid, and infinity."""
    s = np.asarray(sigma, float).ravel()
    s = s[np.isfinite(s)]
    qs = np.quantile(s, np.linspace(0.05, 1.0, 20)) * (1 + 1e-6) if len(s) else []
    return sorted({float(q) for q in qs} | {float("inf")})


def pose_score(R: np.ndarray, t: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray, pts: np.ndarray,
               hull: np.ndarray, sym_R: np.ndarray, sym_t: np.ndarray, diameter: float, width: int
               ) -> tuple[float, float]:
    """The fractions of the BOP19 MSSD and MSPD thresholds one pose passes (strictly below).

    Args:
        R, t: (3, 3), (3,) mm estimate; R_g, t_g the GT pose.
        K: (3, 3) camera; pts: (n, 3) mm model points (MSPD), hull: their convex hull's
            vertices (MSSD, exact there); sym_R (S, 3, 3), sym_t (S, 3) the
            symmetry transforms (identity included); diameter mm; width px of the image.

    Returns:
        (fraction of MSSD thresholds 0.05..0.50 x diameter, fraction of MSPD thresholds
        5..50 px x 640 / width).
    """
    e_ssd = mssd(R, t, R_g, t_g, hull, sym_R, sym_t, diameter=diameter, convex_hull=False)
    e_spd = mspd(R, t, R_g, t_g, K, pts, sym_R, sym_t) * 640.0 / width
    return float(np.mean(e_ssd < MSSD_THS * diameter)), float(np.mean(e_spd < MSPD_THS))


def check_held_out(field: str, split: str, train_split: str, data_source: str, source: str) -> None:
    """Refuse to calibrate on the crops a network trained on.

    Raises:
        ConfigError: ``source`` dataset on ``train_split`` while ``data_source`` (dataset
            or mix) trains on that split's crops; the message starts with ``field``.
    """
    if source == "dataset" and data_source != "online" and split == train_split:
        raise ConfigError(f"{field}: {split!r} is the training split of data.source {data_source} (its crops "
                          "are not held out); name another split")


def online_crops(dataset: str | Path, split: str, obj_id: int, cfg: DataConfig, n: int, seed: int = 0,
                 progress: ProgressCallback | None = None) -> list[dict]:
    """``n`` held-out renders of the online source (seed ``HELD_OUT_SEED + seed``).

    Returns:
        Items ``{"crop" (3, S, S) float32 tensor in [0, 1], "box" (3,) (u0, v0, side) px,
        "bbox" (4,) (x, y, w, h) px of the object, "R" (3, 3), "t" (3,) mm, "K" (3, 3),
        "size" (width, height) px}``.
    """
    from .online import OnlineCrops, camera_matrix

    stream = iter(OnlineCrops(dataset, split, obj_id, cfg, seed=HELD_OUT_SEED + seed, shuffle=False))
    K, size = camera_matrix(cfg.online), (cfg.online.width, cfg.online.height)
    items: list[dict] = []
    while len(items) < n:
        for it in itertools.islice(stream, min(BATCH, n - len(items))):
            items.append({"crop": it["crop"], "box": it["box"].numpy(), "bbox": it["bbox"].numpy(),
                          "R": it["R"].numpy(), "t": it["t"].numpy(), "K": K, "size": size})
        if progress:
            progress(f"obj {obj_id} calibration: crops", len(items), n, {})
    stream.close()  # the renderer's GL context goes now
    return items


def calibration_instances(dataset: str | Path, split: str, obj_id: int, cfg: DataConfig) -> list:
    """The object's GT instances of a split with ``visib_fract >= cfg.min_visib_fract``
    (:func:`model.data.index_instances`).

    Raises:
        FormatError: there is none.
    """
    from .data import index_instances

    inst = index_instances(dataset, split, [obj_id], cfg.min_visib_fract, cfg.min_px)
    if not inst:
        raise bop.FormatError(bop.split_dir(dataset, split), None,
                              f"no instance of object {obj_id} with visib_fract >= {cfg.min_visib_fract} "
                              "to calibrate sigma_o on")
    return inst


def dataset_crops(dataset: str | Path, split: str, obj_id: int, cfg: DataConfig, n: int, seed: int = 0,
                  progress: ProgressCallback | None = None) -> list[dict]:
    """The object's GT instances in a split (visible fraction >= ``cfg.min_visib_fract``),
    at most ``n`` (a random subset, seed ``HELD_OUT_SEED + seed``), each cropped around its
    visible box as ``model predict`` crops a GT detection. Items as :func:`online_crops`,
    ``bbox`` the visible box.

    Raises:
        FormatError: the split has no such instance.
    """
    inst = calibration_instances(dataset, split, obj_id, cfg)
    if len(inst) > n:
        keep = np.random.default_rng(HELD_OUT_SEED + seed).choice(len(inst), n, replace=False)
        inst = [inst[i] for i in sorted(keep)]
    items: list[dict] = []
    image: tuple[tuple[Path, int], np.ndarray] | None = None
    for i, it in enumerate(inst, 1):
        if image is None or image[0] != (it.scene, it.im_id):
            image = ((it.scene, it.im_id), bop.read_rgb(bop.image_path(it.scene, "rgb", it.im_id)))
        rgb = image[1]
        box = crop_box(it.bbox_visib, cfg.box_scale)
        crop = torch.from_numpy(crop_image(rgb, box, cfg.crop_size)).permute(2, 0, 1).float().div_(255)
        items.append({"crop": crop, "box": box, "bbox": np.asarray(it.bbox_visib, np.float64), "R": it.R,
                      "t": it.t, "K": it.K, "size": (rgb.shape[1], rgb.shape[0])})
        if progress and (i % BATCH == 0 or i == len(inst)):
            progress(f"obj {obj_id} calibration: crops", i, len(inst), {})
    return items


@torch.no_grad()
def network_outputs(net: PrimA6D, items: list[dict], device: torch.device | str = "cpu"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The network's keypoints (n, 3, 14, 2) crop px and sigmas (n, 3) on crop items
    (:func:`online_crops`, :func:`dataset_crops`), in eval mode, in batches of ``BATCH``."""
    was_training = net.training
    net.eval()
    kps, sigmas = [], []
    for i in range(0, len(items), BATCH):
        x = torch.stack([it["crop"] for it in items[i:i + BATCH]]).to(device)
        out = net(normalize(x))
        kps.append(out["keypoints"].cpu().numpy().astype(np.float64))
        sigmas.append(out["log_sigma"].exp().cpu().numpy().astype(np.float64))
    net.train(was_training)
    return np.concatenate(kps), np.concatenate(sigmas)


@torch.no_grad()
def calibrate(net: PrimA6D, dataset: str | Path, split: str, obj_id: int, cfg: DataConfig, n: int = 256,
              seed: int = 0, device: torch.device | str = "cpu",
              progress: ProgressCallback | None = None, fit: str = POSE_FIT, source: str = "online") -> dict:
    """Choose sigma_o for one object's network (see the module docstring).

    Args:
        net: the object's network.
        dataset: dataset folder.
        split: the split: the online renders' background images (``online``) or the
            instances calibrated on (``dataset``).
        obj_id: the object.
        cfg: the data configuration (crops).
        n: the number of crops (``dataset``: at most).
        seed: seed of the crop sample.
        device: torch device.
        progress: ``progress(task, done, total, metrics)`` after each batch of crops
            (task ``"obj N calibration: crops"``) and each candidate threshold
            (``"obj N calibration"``, metrics ``{"best"}``: the best score so far), or None.
        fit: the pose fit scored, as ``model predict --fit``: ``box`` (PnP, then the box fit
            on the crop's object box) or ``pnp``.
        source: ``online`` or ``dataset`` (module docstring).

    Returns:
        ``{"sigma_o", "source", "split", "n", "score" (at sigma_o), "score_all_axes" (at
        infinity), "spearman" (3,) rho of sigma against keypoint error per axis (None where
        undefined), "candidates": [{"sigma_o", "estimates", "score", "ar_mssd",
        "ar_mspd"}]}``: estimates out of ``n`` crops, scores in [0, 1].
    """
    if source not in CALIBRATION_SOURCES:
        raise ValueError(f"train.calibrate_on: {source!r} is not one of {', '.join(CALIBRATION_SOURCES)}")
    crops = online_crops if source == "online" else dataset_crops
    items = crops(dataset, split, obj_id, cfg, n, seed, progress)
    mdir = bop.models_dir(dataset)
    info = bop.read_models_info(mdir / "models_info.json")[obj_id]
    sym_R, sym_t = symmetry_transforms(info)
    pts = np.asarray(bop.load_model(bop.model_path(bop.models_dir(dataset, eval_models=True), obj_id)).vertices)
    hull = hull_points(pts)
    kp, sigma = network_outputs(net, items, device)
    kp_img = [to_image(kp[j], it["box"], cfg.crop_size) for j, it in enumerate(items)]
    rows = []
    thresholds = candidates(sigma)
    scored: dict[tuple[int, bytes], tuple[float, float] | None] = {}  # (crop, valid axes) -> score

    def score(j: int, s_o: float) -> tuple[float, float] | None:
        key = (j, (sigma[j] < s_o).tobytes())
        if key not in scored:
            it = items[j]
            sel = select_keypoints(kp_img[j], sigma[j], s_o, info.diameter)
            pose = None if sel is None else solve_pnp(sel[0], sel[1], it["K"])
            if pose is not None and fit == "box":
                boxed = refine_with_box(*pose, sel[0], sel[1], it["K"], hull, it["bbox"], it["size"])
                pose = pose if boxed is None else boxed
            scored[key] = None if pose is None else pose_score(
                *pose, it["R"], it["t"], it["K"], pts, hull, sym_R, sym_t, info.diameter, it["size"][0])
        return scored[key]

    for s_o in thresholds:
        estimates, f_ssd, f_spd = 0, 0.0, 0.0
        for j in range(len(items)):
            ab = score(j, s_o)
            if ab is None:
                continue
            estimates += 1
            f_ssd, f_spd = f_ssd + ab[0], f_spd + ab[1]
        n_items = max(len(items), 1)
        rows.append({"sigma_o": s_o, "estimates": estimates, "score": (f_ssd + f_spd) / (2 * n_items),
                     "ar_mssd": f_ssd / n_items, "ar_mspd": f_spd / n_items})
        if progress:
            progress(f"obj {obj_id} calibration", len(rows), len(thresholds), {"best": max(r["score"] for r in rows)})
    best = max(rows, key=lambda r: (r["score"], r["sigma_o"]))
    err = np.array([keypoint_errors(kp_img[j], it["R"], it["t"], it["K"], info.diameter, sym_R, sym_t)
                    for j, it in enumerate(items)])  # (n, 3) image px
    rho = [spearman(sigma[:, a], err[:, a]) for a in range(3)]
    return {"sigma_o": best["sigma_o"], "source": source, "split": split, "n": len(items), "score": best["score"],
            "score_all_axes": rows[-1]["score"], "spearman": [None if r is None else r.rho for r in rho],
            "candidates": rows}


def calibrate_run(run: str | Path, dataset: str | Path, split: str, obj_ids: list[int] | None = None,
                  n: int | None = None, source: str = "dataset", fit: str = POSE_FIT,
                  device: torch.device | str = "cpu", progress: ProgressCallback | None = None) -> dict[int, dict]:
    """Calibrate sigma_o again for a trained run (``model calibrate``): each object's
    ``model.pt`` gets the new ``sigma_o`` and ``calibration.json`` is replaced.

    Args:
        run: the run folder of ``model train``.
        dataset: dataset folder.
        split: the split (``dataset``: its GT instances; ``online``: its background images).
        obj_ids: the objects; None for all of the run's.
        n: the number of crops; None for the run's ``train.calibrate`` (256 when 0).
        source: ``dataset`` or ``online``.
        fit, device, progress: as :func:`calibrate`.

    Returns:
        ``{obj_id: calibration}`` (:func:`calibrate`'s dict).
    """
    from evaluation.bop import write_json

    from .config import ModelConfig
    from .predict import net_from_checkpoint, read_run
    from .train import _finite, _save, load_checkpoint, object_dir

    meta, ids = read_run(run, obj_ids)
    cfg = ModelConfig.model_validate(meta["config"])
    check_held_out("--split", split, meta.get("split"), cfg.data.source, source)
    count = n if n is not None else (cfg.train.calibrate or 256)
    out = {}
    for o in ids:
        odir = object_dir(run, o)
        ck = load_checkpoint(odir / "model.pt")
        cal = calibrate(net_from_checkpoint(ck, device), dataset, split, o, cfg.data, count, cfg.train.seed, device,
                        progress, fit, source)
        _save({**ck, "sigma_o": cal["sigma_o"]}, odir / "model.pt")
        write_json(odir / "calibration.json", _finite(cal))
        out[o] = cal
    return out
