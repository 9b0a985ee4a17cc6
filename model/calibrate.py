"""The validity threshold sigma_o of Algorithm 1, calibrated on held-out renders and stored
with the weights.

Why: sigma = exp(xi) is the network's estimate of the mean squared keypoint error per
coordinate in crop px (``train.kp_scale`` 1, the authors' convention), so the paper's
sigma_o = 0.4 presumes a network whose good axes err by ~0.6 px. A network trained for
an hour on a CPU errs by a few px on its good axes, and at 0.4 no axis would be valid; the
paper's *rule* (use an axis when its sigma says it is reliable) still holds on the
network's own scale. The threshold is therefore chosen where it matters, on poses:

1. ``n`` held-out crops rendered by the online source (:class:`model.online.OnlineCrops`
   with a seed training never uses, the training augmentation included);
2. the network's keypoints and sigmas; keypoints mapped to the render's image;
3. for each candidate (the 5 %, 10 %, ..., 100 % quantiles of all per-axis sigmas, and
   infinity = every axis): Algorithm 1 + PnP + the box fit (``model predict``'s default)
   per crop, scored as BOP19 scores an image
   with one instance: the fraction of the MSSD thresholds (0.05..0.50 d) and of the MSPD
   thresholds (5..50 px x 640 / width) the pose passes, averaged (a crop without pose
   scores 0); the score of a candidate is the mean over the crops, the held-out
   (AR_mssd + AR_mspd) / 2;
4. sigma_o = the candidate with the highest score (ties: the larger one).

It also reports, per axis, Spearman's rho of sigma against the mean keypoint error (crop
px) on the same held-out crops: whether sigma ranks errors where the test scenes' domain
gap does not enter.

Why that score: it is what the benchmarks report (AR without VSD, which needs depth), and
it grades every pose, where a single cut such as ADD(-S) < 0.1 d counts none of a
CPU-trained network's hex-nut poses (0 of 256) and cannot rank thresholds.

``model train`` runs this after the last epoch (``train.calibrate`` crops, 0 = off) and
writes the result into ``model.pt`` (``sigma_o``) and ``RUN/obj_OBJID/calibration.json``;
``model predict`` uses it when ``--sigma-o`` is not given.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import torch

from evaluation import bop
from evaluation.bop19 import MSPD_THS, MSSD_THS
from evaluation.calibration import spearman
from evaluation.errors import hull_points, mspd, mssd
from evaluation.geometry.primitive import select_keypoints, solve_pnp
from evaluation.geometry.symmetry import symmetry_transforms
from prima6d_common.progress import ProgressCallback

from .boxfit import refine_with_box
from .config import POSE_FIT, DataConfig
from .crop import to_image
from .losses import keypoint_error_px
from .nets import PrimA6D, normalize

#: The seed offset of the held-out renders (training streams use seeds < this).
HELD_OUT_SEED = 987_654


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


@torch.no_grad()
def calibrate(net: PrimA6D, dataset: str | Path, split: str, obj_id: int, cfg: DataConfig, n: int = 256,
              seed: int = 0, device: torch.device | str = "cpu",
              progress: ProgressCallback | None = None, fit: str = POSE_FIT) -> dict:
    """Choose sigma_o for one object's network (see the module docstring).

    Args:
        net: the object's network.
        dataset: dataset folder.
        split: the split whose crops it is calibrated on.
        obj_id: the object.
        cfg: the data configuration (crops).
        n: the number of crops.
        seed: seed of the crop sample.
        device: torch device.
        fit: the pose fit scored, as ``model predict --fit``: ``box`` (PnP, then the box fit
            on the render's box of the projected model) or ``pnp``.
        progress: ``progress(task, done, total, metrics)`` after each batch of renders
            (task ``"obj N calibration: crops"``) and each candidate threshold
            (``"obj N calibration"``, metrics ``{"best"}``: the best score so far), or None.

    Returns:
        ``{"sigma_o", "n", "score" (at sigma_o), "score_all_axes" (at infinity),
        "spearman" (3,) rho of sigma against keypoint error per axis (None where undefined),
        "candidates": [{"sigma_o", "estimates", "score", "ar_mssd", "ar_mspd"}]}``:
        estimates out of ``n`` crops, scores in [0, 1].
    """
    from .online import OnlineCrops, camera_matrix

    stream = iter(OnlineCrops(dataset, split, obj_id, cfg, seed=HELD_OUT_SEED + seed))
    items: list[dict] = []
    while len(items) < n:
        items += itertools.islice(stream, min(64, n - len(items)))
        if progress:
            progress(f"obj {obj_id} calibration: crops", len(items), n, {})
    stream.close()  # the renderer's GL context goes now
    K = camera_matrix(cfg.online)
    mdir = bop.models_dir(dataset)
    info = bop.read_models_info(mdir / "models_info.json")[obj_id]
    sym_R, sym_t = symmetry_transforms(info)
    pts = np.asarray(bop.load_model(bop.model_path(bop.models_dir(dataset, eval_models=True), obj_id)).vertices)
    hull = hull_points(pts)
    was_training = net.training
    net.eval()
    kps, sigmas = [], []
    for i in range(0, len(items), 64):
        x = torch.stack([it["crop"] for it in items[i:i + 64]]).to(device)
        out = net(normalize(x))
        kps.append(out["keypoints"].cpu().numpy().astype(np.float64))
        sigmas.append(out["log_sigma"].exp().cpu().numpy().astype(np.float64))
    net.train(was_training)
    kp, sigma = np.concatenate(kps), np.concatenate(sigmas)
    size = cfg.crop_size
    kp_img = [to_image(kp[j], items[j]["box"].numpy(), size) for j in range(len(items))]
    rows = []
    thresholds = candidates(sigma)
    image_size = (cfg.online.width, cfg.online.height)
    scored: dict[tuple[int, bytes], tuple[float, float] | None] = {}  # (crop, valid axes) -> score

    def score(j: int, s_o: float) -> tuple[float, float] | None:
        key = (j, (sigma[j] < s_o).tobytes())
        if key not in scored:
            it = items[j]
            sel = select_keypoints(kp_img[j], sigma[j], s_o, info.diameter)
            pose = None if sel is None else solve_pnp(sel[0], sel[1], K)
            if pose is not None and fit == "box":
                boxed = refine_with_box(*pose, sel[0], sel[1], K, hull, it["bbox"].numpy(), image_size)
                pose = pose if boxed is None else boxed
            scored[key] = None if pose is None else pose_score(
                *pose, it["R"].numpy(), it["t"].numpy(), K, pts, hull, sym_R, sym_t, info.diameter, cfg.online.width)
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
    err = keypoint_error_px(torch.from_numpy(kp), torch.stack([it["keypoints"] for it in items]).double()).numpy()
    rho = [spearman(sigma[:, a], err[:, a]) for a in range(3)]  # err: (n, 3) crop px
    return {"sigma_o": best["sigma_o"], "n": len(items), "score": best["score"],
            "score_all_axes": rows[-1]["score"], "spearman": [None if r is None else r.rho for r in rho],
            "candidates": rows}
