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
   infinity = every axis): Algorithm 1 + PnP per crop, correct when ADD(-S) < 0.1 d (ADD-S
   for objects with symmetries, as BOP does);
4. sigma_o = the candidate with the most correct poses (ties: the larger one).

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
from evaluation.errors import add_or_adds
from evaluation.geometry.primitive import select_keypoints, solve_pnp

from .config import DataConfig
from .crop import to_image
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


def pose_correct(R: np.ndarray, t: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray,
                 diameter: float, symmetric: bool) -> bool:
    """ADD (or ADD-S when ``symmetric``) below 0.1 x diameter."""
    return float(add_or_adds(R, t, R_g, t_g, pts, symmetric)) < 0.1 * diameter


@torch.no_grad()
def calibrate(net: PrimA6D, dataset: str | Path, split: str, obj_id: int, cfg: DataConfig, n: int = 256,
              seed: int = 0, device: torch.device | str = "cpu") -> dict:
    """Choose sigma_o for one object's network (see the module docstring).

    Returns ``{"sigma_o", "n", "correct" (at sigma_o), "correct_all_axes" (at infinity),
    "candidates": [{"sigma_o", "correct", "estimates"}]}``; counts out of ``n`` crops.
    """
    from .online import OnlineCrops, camera_matrix

    crops = OnlineCrops(dataset, split, obj_id, cfg, seed=HELD_OUT_SEED + seed)
    items = list(itertools.islice(iter(crops), n))
    K = camera_matrix(cfg.online)
    mdir = bop.models_dir(dataset)
    info = bop.read_models_info(mdir / "models_info.json")[obj_id]
    symmetric = bool(len(info.symmetries_discrete) or len(info.symmetries_continuous))
    pts = np.asarray(bop.load_model(bop.model_path(bop.models_dir(dataset, eval_models=True), obj_id)).vertices)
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
    for s_o in candidates(sigma):
        correct = estimates = 0
        for j, it in enumerate(items):
            sel = select_keypoints(kp_img[j], sigma[j], s_o, info.diameter)
            pose = None if sel is None else solve_pnp(sel[0], sel[1], K)
            if pose is None:
                continue
            estimates += 1
            correct += pose_correct(*pose, it["R"].numpy(), it["t"].numpy(), pts, info.diameter, symmetric)
        rows.append({"sigma_o": s_o, "correct": correct, "estimates": estimates})
    best = max(rows, key=lambda r: (r["correct"], r["sigma_o"]))
    return {"sigma_o": best["sigma_o"], "n": len(items), "correct": best["correct"],
            "correct_all_axes": rows[-1]["correct"], "candidates": rows}
