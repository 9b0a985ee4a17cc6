"""The sigma head's fit after training (model/sigma_fit.py): it changes the sigma head only,
and reaches the NLL's stationary point, where the predicted variance matches the squared
keypoint error on average; the fit inside ``model train`` is tested in test_online.py."""

from __future__ import annotations

import itertools

import pytest
import torch

from model.config import SigmaFitConfig, load_config
from model.nets import PrimA6D, normalize
from model.online import OnlineCrops
from model.sigma_fit import SIGMA_FIT_SEED, fit_sigma

from .conftest import REPO

TINY = REPO / "configs" / "model" / "tiny.yaml"


@pytest.mark.parametrize("sigma_input", ["features", "primitives"])
def test_the_fit_changes_the_sigma_head_only_and_matches_the_squared_error(crop_set, sigma_input):
    torch.manual_seed(0)
    net = PrimA6D(width=4, code_dim=8, primitive_depth=18, sigma_input=sigma_input)
    data = load_config(TINY, **{"data.source": "online", "data.online.backgrounds": ["textures"]}).data
    head = {id(p) for p in net.sigma_head.parameters()} | {id(b) for b in net.sigma_head.buffers()}
    before = {k: v.clone() for k, v in net.state_dict(keep_vars=True).items() if id(v) not in head}
    stats = fit_sigma(net, crop_set, "train_pbr", 10, data, SigmaFitConfig(crops=24, epochs=150, lr=0.05, batch_size=24))
    after = net.state_dict(keep_vars=True)
    assert all(torch.equal(v, after[k]) for k, v in before.items())
    assert stats["crops"] == 24 and stats["nll_last"] < stats["nll_first"]
    # the NLL k xi + exp(-xi) ||e||^2 (k = 28) is stationary in the head's last bias where
    # the mean over the crops of exp(-xi) ||e||^2 / k is 1: the same crops again (the
    # stream is deterministic), the network as the fit left it
    same = OnlineCrops(crop_set, "train_pbr", 10, data, seed=SIGMA_FIT_SEED, shuffle=False)
    items = list(itertools.islice(iter(same), 24))
    net.eval()
    with torch.no_grad():
        out = net(normalize(torch.stack([it["crop"] for it in items])))
    sq = ((out["keypoints"] - torch.stack([it["keypoints"] for it in items])) ** 2).sum(dim=(2, 3))  # (24, 3)
    ratio = (torch.exp(-out["log_sigma"]) * sq / 28.0).mean(0)
    assert torch.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_a_fit_without_crops_is_refused(crop_set):
    data = load_config(TINY).data
    with pytest.raises(ValueError, match="sigma_fit.crops"):
        fit_sigma(PrimA6D(width=4, code_dim=8), crop_set, "train_pbr", 10, data, SigmaFitConfig(crops=0))


def test_the_fit_and_the_calibration_report_progress(crop_set):
    """Both run minutes per object after training: each reports its renders and its passes
    (or thresholds), ending at done == total."""
    from model.calibrate import calibrate

    net = PrimA6D(width=4, code_dim=8, primitive_depth=18)
    data = load_config(TINY, **{"data.source": "online", "data.online.backgrounds": ["textures"]}).data
    seen: dict[str, list[tuple[int, int]]] = {}

    def tick(task: str, done: int, total: int, metrics: dict[str, float]) -> None:
        seen.setdefault(task, []).append((done, total))

    fit_sigma(net, crop_set, "train_pbr", 10, data, SigmaFitConfig(crops=70, epochs=3, batch_size=35), progress=tick)
    cal = calibrate(net, crop_set, "train_pbr", 10, data, n=70, progress=tick)
    assert seen["obj 10 sigma fit: crops"] == [(64, 70), (70, 70)]
    assert seen["obj 10 sigma fit"] == [(1, 3), (2, 3), (3, 3)]
    assert seen["obj 10 calibration: crops"] == [(64, 70), (70, 70)]
    n_thresholds = len(cal["candidates"])
    assert seen["obj 10 calibration"] == [(i, n_thresholds) for i in range(1, n_thresholds + 1)]
