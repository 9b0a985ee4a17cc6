"""The sigma head fit after training, on the frozen network and fresh online renders.

Why: trained jointly, the sigma head chases a keypoint net whose errors and features move
at every step, and on a CPU budget it never catches up. Measured (obj 10, cpu.yaml, 15
epochs, 256 held-out online crops, docs/model.md "The CPU recipe"): the jointly trained
head anti-ranks the keypoint errors, Spearman's rho -0.17 / -0.22 / -0.20 (x / y / z); the
same head refit on the frozen network reaches 0.41 / 0.43 / 0.40, and :class:`model.nets.SigmaNet`
(which reads the primitive images) 0.44 / 0.49 / 0.46.

What: ``crops`` crops rendered by the online source (:class:`model.online.OnlineCrops`, a
seed neither training nor the calibration uses, the training augmentation included) go
once through the network in eval mode; the head's inputs (``sigma_in``) and the predicted
keypoints are kept, and the head alone (:attr:`model.nets.PrimA6D.sigma_head`, from its
trained weights, in eval mode: batch-norm statistics as training left them) is fit for ``epochs`` passes with Adam on the same keypoint NLL as
training (``train.kp_scale``, ``train.kp_beta``), so sigma keeps its units (the mean squared
keypoint error per coordinate, crop px / kp_scale). The rest of the network does not
change. ``model train`` runs it after the last epoch and before the sigma_o calibration
(``train.sigma_fit.crops``, 0 = off).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import torch

from prima6d_common.progress import ProgressCallback

from .config import DataConfig, SigmaFitConfig
from .losses import keypoint_nll
from .nets import PrimA6D, normalize

#: The seed offset of the sigma fit's renders (training streams: seed x 1009 + rank; the
#: calibration: model.calibrate.HELD_OUT_SEED + seed).
SIGMA_FIT_SEED = 876_543


def fit_sigma(net: PrimA6D, dataset: str | Path, split: str, obj_id: int, data: DataConfig, fit: SigmaFitConfig,
              kp_scale: float = 1.0, kp_beta: float = 0.0, seed: int = 0,
              device: torch.device | str = "cpu",
              progress: ProgressCallback | None = None) -> dict:
    """Fit ``net.sigma_head`` in place (see the module docstring).

    Args:
        net: the object's trained network.
        dataset: dataset folder (models, backgrounds).
        split: the training split (its images are backgrounds when the config says so).
        obj_id: the object.
        data: the data configuration (crops, online source, augmentation).
        fit: crops, epochs, lr, batch size; ``fit.crops`` must be > 0.
        kp_scale, kp_beta: the keypoint NLL's settings (``train.kp_scale``, ``train.kp_beta``).
        seed: the training seed.
        device: torch device.
        progress: ``progress(task, done, total, metrics)`` after each batch of renders
            (task ``"obj N sigma fit: crops"``) and each pass (``"obj N sigma fit"``,
            metrics ``{"nll"}``), or None.

    Returns:
        ``{"crops", "epochs", "nll_first", "nll_last"}``: the mean keypoint NLL per crop
        (not beta-weighted) over the first and the last pass.
    """
    from .online import OnlineCrops

    if fit.crops <= 0:
        raise ValueError(f"sigma_fit.crops must be > 0, got {fit.crops}")
    stream = iter(OnlineCrops(dataset, split, obj_id, data, seed=SIGMA_FIT_SEED + seed, shuffle=False))
    was_training = net.training
    net.eval()
    inputs, kps, gts = [], [], []
    with torch.no_grad():
        for start in range(0, fit.crops, 64):
            items = list(itertools.islice(stream, min(64, fit.crops - start)))
            out = net(normalize(torch.stack([it["crop"] for it in items]).to(device)))
            inputs.append(out["sigma_in"])
            kps.append(out["keypoints"])
            gts.append(torch.stack([it["keypoints"] for it in items]).to(device))
            if progress:
                progress(f"obj {obj_id} sigma fit: crops", start + len(items), fit.crops, {})
    stream.close()  # the renderer's GL context goes now, not when the generator is collected
    x, kp, gt = torch.cat(inputs), torch.cat(kps), torch.cat(gts)
    head = net.sigma_head  # stays in eval mode: its batch-norm statistics stay as training left them, so
    # the function fit here is the one the test uses (a fit on batch statistics of a small set is not)
    opt = torch.optim.Adam(head.parameters(), lr=fit.lr)
    gen = torch.Generator().manual_seed(SIGMA_FIT_SEED + seed)
    losses = []
    for _ in range(fit.epochs):
        total = 0.0
        for idx in torch.randperm(len(x), generator=gen).split(fit.batch_size):
            idx = idx.to(x.device)
            log_sigma = head(x[idx])
            loss, _ = keypoint_nll(kp[idx], log_sigma, gt[idx], scale=kp_scale, beta=kp_beta)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            with torch.no_grad():  # the plain NLL: beta-weighting grows with sigma
                total += keypoint_nll(kp[idx], log_sigma, gt[idx], scale=kp_scale)[0].item() * len(idx)
        losses.append(total / len(x))
        if progress:
            progress(f"obj {obj_id} sigma fit", len(losses), fit.epochs, {"nll": losses[-1]})
    net.train(was_training)
    return {"crops": len(x), "epochs": fit.epochs, "nll_first": losses[0], "nll_last": losses[-1]}
