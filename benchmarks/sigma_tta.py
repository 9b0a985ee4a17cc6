"""Does the spread of keypoints under crop jitter rank keypoint error better than the learned sigma?

    python benchmarks/sigma_tta.py [--learning-out out/learning] [--samples 16] [--shift 0.12] [--zoom 0.15]

An offline study on a finished run of benchmarks/learning.py (its weights, test scans and
full-axis estimates, ``prima6dfull``): for each estimate, the crop of its GT visible box is
predicted again ``--samples`` times, the first as ``model predict`` crops it and the others
with the centre moved by up to ``--shift`` x side and the side scaled by up to 1 +/- ``--zoom``
(uniform, seeded). Per axis, the test-time-augmentation (TTA) spread is the mean over the 14
keypoints of their squared distance (image px^2) to the mean keypoint of the samples.

Prints, per object, Spearman's rho of the network's sigma and of the TTA spread against the
keypoint error per axis (``evaluation.calibration``, symmetry-aware as in learning.py's table),
and the AR (mssd, mspd) of Algorithm 1 + PnP with the axes valid below sigma_o at the 50/75/90 %
quantiles of each uncertainty's values (oracle thresholds, from the test values themselves) and
with every axis.
Nothing is written. The network, the estimates and their errors are the run's; only the
uncertainty differs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from evaluation import bop, calibration  # noqa: E402
from model import predict as P  # noqa: E402
from model.crop import crop_box, crop_image, to_image  # noqa: E402
from model.nets import normalize  # noqa: E402


QUANTILES = (0.5, 0.75, 0.9)  # sigma_o at these quantiles of each uncertainty's values, then every axis


def tta_spread(pn: P.PoseNet, rgb: np.ndarray, bbox, jitter: np.ndarray, shift: float, zoom: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints of the unjittered crop (3, 14, 2) px and the TTA spread (3,) px^2 of one detection;
    ``jitter`` (n, 3) in [-1, 1], row 0 zeros."""
    b0 = crop_box(bbox, pn.box_scale)
    boxes = []
    for sx, sy, sz in jitter:
        side = b0[2] * (1.0 + zoom * sz)
        c = b0[:2] + 0.5 * b0[2] + np.array([sx, sy]) * shift * b0[2]
        boxes.append(np.array([c[0] - 0.5 * side, c[1] - 0.5 * side, side]))
    crops = np.stack([crop_image(rgb, b, pn.crop_size) for b in boxes])
    with torch.no_grad():
        kp = pn.net(normalize(torch.from_numpy(crops).permute(0, 3, 1, 2).float().div(255)))["keypoints"]
    kps = np.stack([to_image(k, b, pn.crop_size) for k, b in zip(kp.numpy().astype(np.float64), boxes, strict=True)])
    return kps[0], ((kps - kps.mean(0)) ** 2).sum(-1).mean(-1).mean(0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--learning-out", type=Path, default=REPO / "out" / "learning")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--shift", type=float, default=0.12)
    ap.add_argument("--zoom", type=float, default=0.15)
    a = ap.parse_args()
    ds, res = a.learning_out / "builtin", a.learning_out / "results" / "prima6dfull_builtin-test.csv"
    if not res.is_file():
        raise SystemExit(f"sigma_tta: error: {res}: missing; run benchmarks/learning.py first")
    ests = bop.read_results(res)
    uncs = bop.read_uncertainty(bop.uncertainty_path(res), ests)
    nets = P.load_pose_nets(a.learning_out / "run")
    rng = np.random.default_rng(0)
    jitter = np.vstack([np.zeros(3), rng.uniform(-1, 1, (a.samples - 1, 3))])
    per_image: dict[tuple[int, int], list] = {}
    scene_gt: dict[int, tuple[dict, dict]] = {}
    spread = []
    for e, u in zip(ests, uncs, strict=True):
        key = (e.scene_id, e.im_id)
        if key not in per_image:
            sdir = bop.scene_dir(ds, "test", e.scene_id)
            if e.scene_id not in scene_gt:  # each scene's GT read once
                scene_gt[e.scene_id] = (bop.read_scene_gt(sdir / "scene_gt.json"),
                                        bop.read_scene_gt_info(sdir / "scene_gt_info.json"))
            gts, infos = (g[e.im_id] for g in scene_gt[e.scene_id])
            rgb = bop.read_rgb(bop.image_path(sdir, "rgb", e.im_id))
            per_image[key] = [(d.obj_id, *tta_spread(nets[d.obj_id], rgb, d.bbox, jitter, a.shift, a.zoom))
                              for d in P.gt_detections(sdir, e.im_id, gts, infos, set(nets), masks=False)]
        # the detection of this estimate: the one whose unjittered keypoints are its keypoints
        o, kp, s = min((c for c in per_image[key] if c[0] == e.obj_id), key=lambda c: np.abs(c[1] - u.keypoints).max())
        if np.abs(kp - u.keypoints).max() > 0.05:
            raise SystemExit(f"sigma_tta: error: no detection of {res} estimate {key} obj {o} reproduces its keypoints")
        spread.append(s)
    print(f"{a.samples} crops per estimate, shift {a.shift}, zoom {a.zoom}; Spearman rho against keypoint error x/y/z")
    for o in sorted({e.obj_id for e in ests}):
        idx = [i for i, e in enumerate(ests) if e.obj_id == o]
        for name, sig in (("network sigma", [uncs[i].sigma for i in idx]), ("TTA spread", [spread[i] for i in idx])):
            uu = [bop.Uncertainty(uncs[i].scene_id, uncs[i].im_id, o, np.asarray(s, float), uncs[i].valid_axes,
                                  uncs[i].sigma_valid_norm, uncs[i].keypoints) for i, s in zip(idx, sig, strict=True)]
            allsig = np.concatenate([u.sigma for u in uu])
            values = [*np.quantile(allsig, QUANTILES), np.inf]
            rep = calibration.analyze(ds, [ests[i] for i in idx], uu, out_dir=a.learning_out / "sigma_tta",
                                      split="test", plots=False, sigma_o_values=values)
            rho = "/".join("-" if c is None else f"{c.rho:.2f}" for c in rep.spearman_keypoint)
            ar = ", ".join(f"{'all' if np.isinf(p.sigma_o) else f'q{q:.2f}'} {p.ar:.3f}"
                           for q, p in zip([*QUANTILES, 1.0], rep.sweep, strict=True))
            print(f"obj {o} ({len(idx)} estimates): {name:13s} rho {rho}; AR (mssd, mspd) at sigma_o = quantile "
                  f"of its values: {ar}")


if __name__ == "__main__":
    main()
