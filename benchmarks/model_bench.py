"""PrimA6D++ on this machine: speed, primitive quality vs sigma, and accuracy of a tiny run.

    python benchmarks/model_bench.py [--out out/bench-model] [--train-scenes 12] [--test-scenes 3]
                                     [--objects 10,5] [--config configs/model/tiny.yaml] [--epochs N]

1. Speed (medians of several runs, 2 CPU threads): a training step (forward + backward +
   Adam, batch 32, 64x64) and inference crops per second (eval mode, batches of 1/8/32),
   at the tiny width (16) and the paper's (64).
2. A small builtin dataset made with `datagen render` (configs/datagen/demo-train.yaml),
   the pose networks trained with `model train` (wall time recorded), and held-out test
   scenes (split test, BOP19 targets).
3. On the test scenes with GT detections: `model predict` with keypoint selection
   (valid axes, sigma_o 0.4) and without (full axis: sigma_o = inf), each scored by
   `evaluate` (AR_vsd, AR_mssd, AR_mspd, AR, ADD(-S)@0.1d), per object.
4. Reconstruction quality of each primitive axis (SSIM, scikit-image) against its
   predicted sigma: Spearman correlation of sigma with 1 - SSIM, per axis.

Every stage reuses what a previous run of this script left in --out (delete it to redo).
The figures are those of the scale stated in the output; a tiny CPU run is far from the
paper's (100K images per object, 220 epochs).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr
from skimage.metrics import structural_similarity

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _sh(*args: str) -> float:
    """Run a CLI like a user; return its wall time (s)."""
    t0 = time.perf_counter()
    r = subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, check=False)
    if r.returncode != 0:
        sys.exit(f"{' '.join(args)} failed:\n{r.stderr[-3000:]}")
    return time.perf_counter() - t0


def speed(widths: tuple[int, ...] = (16, 64), repeats: int = 5) -> dict:
    """Training step time (s) and inference crops/s per network width."""
    from model import losses as L
    from model.nets import PrimA6D

    torch.set_num_threads(2)
    out = {}
    for w in widths:
        torch.manual_seed(0)
        net = PrimA6D(width=w, code_dim=128 if w >= 64 else 64)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        x, prim = torch.randn(32, 3, 64, 64), torch.rand(32, 3, 3, 64, 64)
        kp = torch.rand(32, 3, 14, 2) * 64
        times = []
        for i in range(repeats + 1):
            t0 = time.perf_counter()
            o = net(x)
            loss = L.reconstruction_loss(o["primitives"], prim)[0] + 0.1 * L.keypoint_nll(
                o["keypoints"], o["log_sigma"], kp, beta=1.0)[0]
            opt.zero_grad()
            loss.backward()
            opt.step()
            if i:  # the first step warms up the allocator
                times.append(time.perf_counter() - t0)
        net.eval()
        inf = {}
        with torch.no_grad():
            for b in (1, 8, 32):
                xb = torch.randn(b, 3, 64, 64)
                net(xb)
                runs = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    net(xb)
                    runs.append(b / (time.perf_counter() - t0))
                inf[b] = statistics.median(runs)
        out[w] = {"train_step_s": statistics.median(times), "crops_per_s": inf,
                  "params": sum(p.numel() for p in net.parameters())}
    return out


def primitive_quality(dataset: Path, run: Path, obj_ids: list[int]) -> dict:
    """Per object and axis: mean SSIM of the predicted primitive and Spearman(sigma, 1 - SSIM)
    over the test crops (GT detections, no jitter)."""
    from model.config import DataConfig
    from model.data import CropDataset
    from model.nets import normalize
    from model.predict import load_pose_nets

    nets = load_pose_nets(run, obj_ids)
    res = {}
    for o in obj_ids:
        ds = CropDataset(dataset, "test", o, DataConfig(augment=None, min_visib_fract=0.1), train=False)
        ssim, sig = [], []
        with torch.no_grad():
            for i in range(len(ds)):
                it = ds[i]
                out = nets[o].net(normalize(it["crop"][None]))
                pred = out["primitives"][0].numpy()
                gt = it["primitives"].numpy()
                ssim.append([structural_similarity(gt[a], pred[a], channel_axis=0, data_range=1.0) for a in range(3)])
                sig.append(out["log_sigma"][0].exp().numpy())
        ssim_a, sig_a = np.array(ssim), np.array(sig)
        res[o] = {"crops": len(ds),
                  "ssim_mean": ssim_a.mean(0).round(3).tolist(),
                  "sigma_median": np.median(sig_a, 0).round(3).tolist(),
                  "spearman_sigma_vs_1-ssim": [round(float(spearmanr(sig_a[:, a], 1 - ssim_a[:, a])[0]), 3)
                                               for a in range(3)]}
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=REPO / "out" / "bench-model")
    ap.add_argument("--train-scenes", type=int, default=12)
    ap.add_argument("--test-scenes", type=int, default=3)
    ap.add_argument("--obj-ids", default="10,5")
    ap.add_argument("--config", type=Path, default=REPO / "configs" / "model" / "tiny.yaml")
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    ids = [int(v) for v in args.obj_ids.split(",")]
    report: dict = {"scale": {}}

    if not args.skip_speed:
        report["speed"] = speed()
        print("speed (2 threads, batch 32 at 64x64):")
        for w, s in report["speed"].items():
            print(f"  width {w:3d} ({s['params'] / 1e6:.1f} M params): train step {s['train_step_s'] * 1000:.0f} ms"
                  f" ({32 / s['train_step_s']:.0f} crops/s); inference " +
                  ", ".join(f"batch {b}: {v:.0f} crops/s" for b, v in s["crops_per_s"].items()))

    data = out / "data"
    dg_cfg = str(REPO / "configs" / "datagen" / "demo-train.yaml")
    obj_args = [a for o in ids for a in ("--obj-ids", str(o))]
    t = _sh("datagen", "render", "--objects", "builtin", *obj_args, "--dataset", str(data), "--split", "train_pbr",
            "--scenes", str(args.train_scenes), "--config", dg_cfg, "--seed", "1", "--resume")
    t += _sh("datagen", "render", "--objects", "builtin", *obj_args, "--dataset", str(data), "--split", "test",
             "--scenes", str(args.test_scenes), "--config", dg_cfg, "--seed", "1000", "--resume")
    report["scale"]["datagen_s"] = round(t, 1)

    run = out / "run"
    t0 = time.perf_counter()
    cmd = ["model", "train", "--dataset", str(data), "--obj-ids", args.obj_ids, "--config", str(args.config),
           "--run", str(run), "--no-segnet", "--resume"]
    if args.epochs:
        cmd += ["--epochs", str(args.epochs)]
    _sh(*cmd)
    report["scale"]["train_s"] = round(time.perf_counter() - t0, 1)
    from model.config import load_config
    from model.data import index_instances

    cfg = load_config(args.config, **{"train.epochs": args.epochs})
    report["scale"] |= {
        "train_images": 5 * args.train_scenes, "test_images": 5 * args.test_scenes, "epochs": cfg.train.epochs,
        "width": cfg.net.width,
        "train_crops": {o: len(index_instances(data, "train_pbr", [o], cfg.data.min_visib_fract, cfg.data.min_px))
                        for o in ids}}

    report["accuracy"] = {}
    for name, sigma_o in (("valid-axis", "0.4"), ("full-axis", "1e9")):
        csv = out / f"prima6d{name.replace('-', '')}_bench-test.csv"
        _sh("model", "predict", "--dataset", str(data), "--split", "test", "--run", str(run), "--out", str(csv),
            "--detections", "gt", "--sigma-o", sigma_o)
        ev = out / f"eval-{name}"
        _sh("evaluate", "--metric", "bop,add", "--dataset", str(data), "--split", "test", "--results", str(csv),
            "--out", str(ev))
        s = json.loads((ev / "scores.json").read_text())
        n_est = sum(1 for _ in csv.open()) - 1
        report["accuracy"][name] = {"estimates": n_est, "all": {k: s[k] for k in (
            "bop19_average_recall", "bop19_average_recall_vsd", "bop19_average_recall_mssd",
            "bop19_average_recall_mspd", "add_s_accuracy_0.1d")}, "per_object": s["per_object"]}
    report["primitives"] = primitive_quality(data, run, ids)

    sc = report["scale"]
    print(f"\nscale: {sc['train_images']} training images ({sc['train_crops']} crops per object), "
          f"{sc['epochs']} epochs at width {sc['width']}; datagen {sc['datagen_s']} s, training {sc['train_s']} s; "
          f"{sc['test_images']} held-out test images, GT detections")
    print(f"{'selection':<11} {'obj':>4} {'AR':>6} {'AR_vsd':>7} {'AR_mssd':>8} {'AR_mspd':>8} {'ADD(-S)':>8}")
    keys = ("bop19_average_recall", "bop19_average_recall_vsd", "bop19_average_recall_mssd",
            "bop19_average_recall_mspd", "add_s_accuracy_0.1d")
    for name, acc in report["accuracy"].items():
        rows = [(str(o), acc["per_object"].get(str(o), {})) for o in ids] + [("all", acc["all"])]
        for o, v in rows:
            print(f"{name:<11} {o:>4} " + " ".join(f"{v.get(k, float('nan')):>{w}.3f}"
                                                   for k, w in zip(keys, (6, 7, 8, 8, 8), strict=True)))
        print(f"{'':<11} estimates: {acc['estimates']}")
    print("\nprimitive quality (test crops): mean SSIM x/y/z, median sigma x/y/z, Spearman(sigma, 1-SSIM) x/y/z")
    for o, p in report["primitives"].items():
        print(f"  obj {o}: SSIM {p['ssim_mean']}, sigma {p['sigma_median']}, rho {p['spearman_sigma_vs_1-ssim']}"
              f" ({p['crops']} crops)")
    (out / "report.json").write_text(json.dumps(report, indent=1, default=str))
    print(f"\nwrote {out / 'report.json'}")


if __name__ == "__main__":
    main()
