"""The GPU path (marked gpu, skipped by default and where no CUDA device is present):
``configs/model/gpu.yaml`` trains unchanged on CUDA, only shortened, and its weights
predict on the CPU as on the GPU."""

from __future__ import annotations

import pytest
import torch

from model.config import load_config
from model.predict import load_pose_nets
from model.train import train

from .conftest import REPO

pytestmark = [pytest.mark.gpu,
              pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")]

GPU = REPO / "configs" / "model" / "gpu.yaml"


def test_gpu_recipe_trains_on_cuda_and_its_weights_agree_across_devices(crop_set, tmp_path):
    cfg = load_config(GPU, **{"train.epochs": 2, "data.online.epoch_size": 512, "train.calibrate": 64,
                              "seg.enabled": False})
    run = tmp_path / "run"
    meta = train(crop_set, "train_pbr", [10], cfg, run, device="cuda")
    assert meta["config"]["data"]["source"] == "online"
    log = (run / "obj_000010" / "log.csv").read_text().splitlines()
    assert len(log) == 1 + cfg.train.epochs
    gpu, cpu = load_pose_nets(run, device="cuda")[10], load_pose_nets(run, device="cpu")[10]
    assert next(gpu.net.parameters()).is_cuda and gpu.sigma_o == cpu.sigma_o
    x = torch.rand(4, 3, 64, 64)
    with torch.no_grad():
        a, b = gpu.net.eval()(x.cuda()), cpu.net.eval()(x)
    # float32 on two devices: the same network up to rounding
    assert torch.allclose(a["keypoints"].cpu(), b["keypoints"], atol=1e-2)
    assert torch.allclose(a["log_sigma"].cpu(), b["log_sigma"], atol=1e-3)
