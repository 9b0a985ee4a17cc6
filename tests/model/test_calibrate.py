"""sigma_o calibration (model/calibrate.py): its candidate thresholds and its pose criterion
(BOP19's MSSD and MSPD threshold fractions) against hand values; the calibration on a
dataset split with exact keypoints; ``model calibrate``. The calibration inside training is
tested in test_online.py."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import torch

from model.calibrate import calibrate, candidates, pose_score
from model.config import ConfigError, load_config
from model.crop import crop_box
from model.data import index_instances, keypoint_targets, object_diameters
from model.train import calibration_split
from tests.cli import run

from .conftest import REPO

TINY = REPO / "configs" / "model" / "tiny.yaml"


def test_calibration_candidates_and_the_pose_criterion():
    c = candidates(np.arange(1.0, 101.0))
    assert c[-1] == float("inf") and all(a < b for a, b in itertools.pairwise(c))
    assert 100.0 < c[-2] < 100.001  # the largest sigma itself is valid at the top quantile
    # a pure translation of 12 mm along x, model points in the plane z = 0 at depth 500 mm:
    # MSSD = 12 mm (passes 15..50 of 5..50 mm, d = 100 mm: 8 of 10); every point moves
    # f dx / z = 500 x 12 / 500 = 12 px (passes 15..50 px: 8 of 10), or 24 px after the
    # 640 / 320 scaling of a 320 px wide image (passes 25..50: 6 of 10)
    g = np.random.default_rng(0)
    pts = np.c_[g.uniform(-40, 40, (50, 2)), np.zeros(50)]
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    R, t = np.eye(3), np.array([0.0, 0.0, 500.0])
    sym = (np.eye(3)[None], np.zeros((1, 3)))
    assert pose_score(R, t + [12.0, 0, 0], R, t, K, pts, pts, *sym, 100.0, 640) == pytest.approx((0.8, 0.8))
    assert pose_score(R, t + [12.0, 0, 0], R, t, K, pts, pts, *sym, 100.0, 320) == pytest.approx((0.8, 0.6))
    # beyond a diameter, no MSSD threshold passes (BOP's shortcut)
    assert pose_score(R, t + [0, 0, 100.0], R, t, K, pts, pts, *sym, 100.0, 640)[0] == 0.0


class _Oracle(torch.nn.Module):
    """A stand-in network that returns given keypoints (crop px) in call order and a fixed
    sigma per axis."""

    def __init__(self, keypoints: np.ndarray, sigma: tuple[float, float, float]) -> None:
        super().__init__()
        self.kp, self.sigma, self.done = torch.from_numpy(keypoints).float(), torch.tensor(sigma).log(), 0

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        kp = self.kp[self.done:self.done + len(x)]
        self.done += len(x)
        return {"keypoints": kp, "log_sigma": self.sigma.expand(len(x), 3)}


def _visible_instances(dataset, obj_id: int, min_visib: float) -> list[tuple[int, int, int]]:
    """(scene, image, gt) of the object's instances with visib_fract >= min_visib, read
    from the JSON files directly."""
    out = []
    for sdir in sorted((dataset / "train_pbr").iterdir()):
        gt = json.loads((sdir / "scene_gt.json").read_text())
        info = json.loads((sdir / "scene_gt_info.json").read_text())
        for im in sorted(gt, key=int):
            for k, (g, i) in enumerate(zip(gt[im], info[im])):
                if g["obj_id"] == obj_id and i["visib_fract"] >= min_visib and i["px_count_visib"] >= 1:
                    out.append((int(sdir.name), int(im), k))
    return out


def test_dataset_calibration_on_exact_keypoints_recovers_every_pose(crop_set):
    """``calibrate_on: dataset``: every visible GT instance of the split is a crop, at its
    own camera; with the exact keypoints (the GT pose's, in the crop as model predict cuts a
    GT detection) PnP returns the GT pose, so every candidate with a valid axis passes all
    MSSD and MSPD thresholds: score 1, and the tie goes to the largest threshold (inf).
    (PnP alone: the box fit trades exact keypoints for box edges known to a pixel.)"""
    data = load_config(TINY).data
    inst = index_instances(crop_set, "train_pbr", [10], data.min_visib_fract, data.min_px)
    assert [(i.scene_id, i.im_id, i.gt_id) for i in inst] == _visible_instances(crop_set, 10, data.min_visib_fract)
    diameter = object_diameters(crop_set)[10]
    kp = np.stack([keypoint_targets(i.R, i.t, i.K, diameter, crop_box(i.bbox_visib, data.box_scale), data.crop_size)
                   for i in inst])
    cal = calibrate(_Oracle(kp, (1.0, 2.0, 3.0)), crop_set, "train_pbr", 10, data, n=1000, fit="pnp",
                    source="dataset")
    assert cal["source"] == "dataset" and cal["n"] == len(inst)
    assert all(r["estimates"] == len(inst) and r["score"] == pytest.approx(1.0) for r in cal["candidates"])
    assert cal["sigma_o"] == float("inf") and cal["spearman"] == [None, None, None]  # constant sigma: no rank
    # at most n crops: a subset
    few = calibrate(_Oracle(kp, (1.0, 2.0, 3.0)), crop_set, "train_pbr", 10, data, n=3, source="dataset")
    assert few["n"] == 3


def test_a_calibration_split_without_the_object_fails_before_training(crop_set, tmp_path):
    from evaluation.bop import FormatError
    from model.train import train

    cfg = load_config(TINY, **{"data.source": "online", "data.online.backgrounds": ["textures"], "data.min_px": 10**9,
                               "train.calibrate": 8, "train.calibrate_on": "dataset", "seg.enabled": False})
    with pytest.raises(FormatError, match="no instance of object 10"):
        train(crop_set, "train_pbr", [10], cfg, tmp_path / "run", device="cpu")
    assert not (tmp_path / "run" / "run.json").exists()


def test_calibrating_on_the_crops_a_dataset_source_trains_on_is_refused():
    cfg = load_config(TINY, **{"train.calibrate": 8, "train.calibrate_on": "dataset"})
    with pytest.raises(ConfigError, match="train.calibrate_split: 'train_pbr' is the training split"):
        calibration_split(cfg, "train_pbr")
    assert calibration_split(cfg.model_copy(update={"train": cfg.train.model_copy(
        update={"calibrate_split": "val"})}), "train_pbr") == "val"
    online = load_config(TINY, **{"data.source": "online", "train.calibrate": 8, "train.calibrate_on": "dataset"})
    assert calibration_split(online, "train_pbr") == "train_pbr"  # online crops: the images are held out
    with pytest.raises(ConfigError, match="calibrate_on"):
        load_config(TINY, **{"train.calibrate_on": "disk"})


def test_model_calibrate_rewrites_the_threshold_of_a_trained_run(crop_set, tmp_path):
    """``model calibrate`` on a run trained without calibration: model.pt gets the sigma_o
    of calibration.json, which predict then uses; bad input is one line, exit 2."""
    from model.predict import load_pose_nets
    from model.train import load_checkpoint, train

    run_dir = tmp_path / "run"
    cfg = load_config(TINY, **{"data.source": "online", "data.online.backgrounds": ["textures"],
                               "data.online.epoch_size": 4, "train.epochs": 1, "train.batch_size": 4,
                               "seg.enabled": False})
    train(crop_set, "train_pbr", [10], cfg, run_dir, device="cpu")
    assert load_pose_nets(run_dir)[10].sigma_o is None
    r = run("model", "calibrate", "--run", run_dir, "--dataset", crop_set, "--split", "train_pbr", "--crops", "5",
            "--device", "cpu")
    assert r.returncode == 0, r.stderr
    cal = json.loads((run_dir / "obj_000010" / "calibration.json").read_text())
    assert cal["source"] == "dataset" and cal["n"] == 5 and "obj 10: sigma_o" in r.stdout
    stored = load_checkpoint(run_dir / "obj_000010" / "model.pt")["sigma_o"]
    assert stored == (float("inf") if cal["sigma_o"] is None else cal["sigma_o"])
    assert load_pose_nets(run_dir)[10].sigma_o == stored
    for args, needle in ((["--on", "disk"], "--on: 'disk'"), (["--obj-ids", "5"], "object 5 was not trained"),
                         (["--split", "nope"], "nope")):
        r = run("model", "calibrate", "--run", run_dir, "--dataset", crop_set, "--device", "cpu", *args)
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = run("model", "calibrate", "--run", tmp_path, "--dataset", crop_set)
    assert r.returncode == 2 and "not a training run folder" in r.stderr, r.stderr
    # a run trained on the crops of a dataset split is not calibrated on that split
    ds_run = tmp_path / "run-ds"
    train(crop_set, "train_pbr", [10], load_config(TINY, **{"train.epochs": 1, "train.max_samples": 4,
                                                             "train.batch_size": 4, "seg.enabled": False}),
          ds_run, device="cpu")
    r = run("model", "calibrate", "--run", ds_run, "--dataset", crop_set, "--split", "train_pbr", "--device", "cpu")
    assert r.returncode == 2 and "'train_pbr' is the training split" in r.stderr, r.stderr
