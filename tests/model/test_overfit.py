"""The network and losses learn: overfitting a handful of real crops, the keypoint error
falls by an order of magnitude, and an axis whose targets are corrupted by fresh noise at
every step gets a larger sigma than the clean axes (uncertainty learned without labels)."""

from __future__ import annotations

import numpy as np
import torch

from model import losses as L
from model.config import DataConfig
from model.data import CropDataset
from model.nets import PrimA6D, normalize

NOISE_PX = 4.0  # std of the corruption of the z-axis keypoints, fresh at every step


def test_overfit_few_crops_and_sigma_flags_the_corrupted_axis(crop_set):
    torch.manual_seed(0)
    ds = CropDataset(crop_set, "train_pbr", 10, DataConfig(augment=None, min_visib_fract=0.1), train=False)
    n = min(6, len(ds))
    items = [ds[i] for i in range(n)]
    x = normalize(torch.stack([it["crop"] for it in items]))
    prims = torch.stack([it["primitives"] for it in items])
    kp = torch.stack([it["keypoints"] for it in items])
    net = PrimA6D(width=16, code_dim=64)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    # decayed, since Adam at a constant 1e-3 oscillates by several px around the fit (with
    # denoised renders the last of 250 steps was at 8 px, after 0.8 px at step 200)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, 250, eta_min=2e-4)
    g = torch.Generator().manual_seed(1)
    first = None
    for _ in range(250):
        target = kp.clone()
        target[:, 2] += NOISE_PX * torch.randn(target[:, 2].shape, generator=g)
        out = net(x)
        rec, _ = L.reconstruction_loss(out["primitives"], prims)
        nll, _ = L.keypoint_nll(out["keypoints"], out["log_sigma"], target, beta=1.0)
        loss = rec + 0.1 * nll
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if first is None:
            first = L.keypoint_error_px(out["keypoints"], kp).detach().mean(0)
    with torch.no_grad():  # train mode: batch statistics of the very batch it was fitted to
        out = net(x)
    err = L.keypoint_error_px(out["keypoints"], kp).mean(0)
    sigma = out["log_sigma"].exp().mean(0)
    assert torch.all(err[:2] < first[:2] / 10), (first, err)
    # the optimal sigma of an axis is its mean squared error per coordinate (px^2): >= 16 for
    # the corrupted axis (the noise alone), far less for the clean ones once fitted
    assert sigma[2] > 4 * sigma[:2].max(), sigma
    assert np.isfinite(sigma.numpy()).all()
