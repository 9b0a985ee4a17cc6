"""How far apart are a trained run's keypoints on its own renders and on path-traced crops?

    python benchmarks/domain_gap.py --run RUN --dataset DIR [--split val_pbr]
                                    [--backgrounds train_pbr] [--crops 512]

Per object of a ``model train`` run: the median keypoint error per axis (image px, the
least over the object's symmetries, as ``evaluate calibration``) of its network on

- ``online``: fresh renders of the online source (``model.calibrate.online_crops``: a
  seed training never uses, the training augmentation included; backgrounds from the
  ``--backgrounds`` split), and
- ``--split``: the GT instances of a dataset split, cropped as ``model predict`` crops a
  GT detection (``model.calibrate.dataset_crops``), e.g. the held-out path-traced images
  of ``prima6d demo``'s ``calibration`` section (val_pbr).

A network that is good on the first and poor on the second has learnt its renderer, not
the object (docs/model.md, "Path-traced crops in the batch"). Offline, about a minute
per object on 2 cores; no test data is read.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from evaluation import bop
from evaluation.calibration import keypoint_errors
from evaluation.geometry.symmetry import symmetry_transforms
from model.calibrate import dataset_crops, network_outputs, online_crops
from model.config import ModelConfig
from model.crop import to_image
from model.predict import net_from_checkpoint, read_run
from model.train import load_checkpoint, object_dir


def median_errors(net: torch.nn.Module, items: list[dict], info: bop.ModelInfo, crop_size: int) -> np.ndarray:
    """(3,) median keypoint error per axis, image px, of ``net`` on crop items
    (``model.calibrate`` item dicts)."""
    kp, _ = network_outputs(net, items)
    sym_R, sym_t = symmetry_transforms(info)
    err = np.array([keypoint_errors(to_image(kp[j], it["box"], crop_size), it["R"], it["t"], it["K"],
                                    info.diameter, sym_R, sym_t) for j, it in enumerate(items)])
    return np.median(err, axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--split", default="val_pbr", help="the path-traced split (GT instances)")
    ap.add_argument("--backgrounds", default="train_pbr", help="the split of the online renders' backgrounds")
    ap.add_argument("--crops", type=int, default=512, help="crops per source (the split's: at most)")
    args = ap.parse_args()
    meta, ids = read_run(args.run, None)
    cfg = ModelConfig.model_validate(meta["config"])
    infos = bop.read_models_info(bop.models_dir(args.dataset) / "models_info.json")
    print(f"| object | online renders x/y/z px (n) | {args.split} x/y/z px (n) |\n|---|---|---|")
    for o in ids:
        net = net_from_checkpoint(load_checkpoint(object_dir(args.run, o) / "model.pt"), "cpu")
        cells = []
        for items in (online_crops(args.dataset, args.backgrounds, o, cfg.data, args.crops, cfg.train.seed),
                      dataset_crops(args.dataset, args.split, o, cfg.data, args.crops, cfg.train.seed)):
            med = median_errors(net, items, infos[o], cfg.data.crop_size)
            cells.append("/".join(f"{v:.1f}" for v in med) + f" ({len(items)})")
        print(f"| {o} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
