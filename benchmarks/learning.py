"""Does the pose network learn on a CPU? The default CPU recipe, trained and tested as a user would.

    python benchmarks/learning.py [--config benchmarks/learning.yaml] [--out out/learning]
                                  [--report benchmarks/results/learning.md]

The config is a ``prima6d demo`` config (configs/demo/*.yaml format). Steps:

1. the demo's stages (prima6d/demo.py): path-traced training images (half of each batch,
   and backgrounds for the online crops), rendered robot scans of objects 10 (l_bracket,
   asymmetric) and 5 (hex_nut, 6-fold symmetric) that training never sees (``datagen
   scan``, split test), held-out path-traced scenes for sigma_o (the config's
   ``calibration`` section: ``datagen render`` of split val_pbr), ``model train`` with the
   config's model recipe (``configs/model/cpu.yaml``: crops rendered on the fly mixed with
   crops of the training images; sigma_o calibrated on val_pbr), ``model predict`` with
   GT detections (RGB, and RGB + ICP on depth) at the calibrated sigma_o stored with the
   weights, ``slam refine`` of both, ``evaluate``;
2. full axis: the demo's every-axis stage (``model predict --sigma-o inf``), scored the same way;
3. per object, on the test crops (GT visible boxes, as predict crops them): the SSIM of each
   predicted primitive image against the rendered one (scikit-image, RGB, data range 1);
4. per object, from the full-axis estimates matched to the ground truth
   (``evaluation.calibration``): the median keypoint error per axis (image px), Spearman's
   rho of sigma against keypoint error per axis and of ||sigma_valid|| against ADD(-S).

Prints one table and the issue's bars with PASS / FAIL, and writes the report (Markdown)
and its JSON beside it. Training minutes, epochs and steps per object come from the run's
log.csv, the seed and the short starts' scores from starts.json (``train.starts``); the
minutes include the discarded starts.
A second run reuses what the first finished in --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.paper.run import per_object_calibration  # noqa: E402
from evaluation import bop  # noqa: E402
from evaluation.bop.atomic import write_text  # noqa: E402
from prima6d import demo as D  # noqa: E402
from prima6d.config import load_config  # noqa: E402

#: (row label, result method) of the table
METHODS = (("RGB single view", "prima6drgb"), ("RGB graph", "slamrgb"),
           ("RGB-D (ICP) single view", "prima6drgbd"), ("RGB-D (ICP) graph", "slamrgbd"),
           ("RGB single view, full axis", D.FULL))
SCORES = (("bop19_average_recall", "AR"), ("bop19_average_recall_vsd", "AR_vsd"),
          ("bop19_average_recall_mssd", "AR_mssd"), ("bop19_average_recall_mspd", "AR_mspd"),
          ("add_s_accuracy_0.1d", "ADD(-S)"))


def train_log(run: Path, obj_id: int) -> dict:
    """One object's training from its log.csv and starts.json: ``minutes`` (the epoch times,
    the discarded starts' included), ``epochs`` and ``steps`` of the chosen seed's training
    (a log without a steps column counts 50 steps an epoch, cpu.yaml's), its ``seed`` and
    ``starts`` (seed, keypoint error px, steps, minutes per start; [] with one start)."""
    odir = run / f"obj_{obj_id:06d}"
    with (odir / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    minutes = sum(float(r["seconds"]) for r in rows) / 60.0
    starts_path = odir / "starts.json"
    info = json.loads(starts_path.read_text()) if starts_path.is_file() else {"starts": []}
    seed = info.get("chosen", json.loads((run / "run.json").read_text())["config"]["train"]["seed"])
    minutes += sum(r["minutes"] for r in info["starts"] if r["seed"] != seed)
    return {"train_minutes": minutes, "epochs": len(rows), "steps": sum(int(float(r.get("steps") or 50)) for r in rows),
            "seed": seed, "starts": info["starts"]}


@torch.no_grad()
def primitive_ssim(data: Path, run: Path, obj_id: int) -> list[float]:
    """Mean SSIM per axis (x, y, z) of the predicted primitives on the test crops."""
    from skimage.metrics import structural_similarity

    from model.config import DataConfig
    from model.data import CropDataset
    from model.nets import normalize
    from model.predict import load_pose_nets

    pn = load_pose_nets(run, [obj_id])[obj_id]
    cfg = DataConfig(crop_size=pn.crop_size, box_scale=pn.box_scale, augment=None, min_visib_fract=0.1, min_px=16)
    ds = CropDataset(data, "test", obj_id, cfg, train=False)
    out: list[list[float]] = [[], [], []]
    for i in range(0, len(ds), 32):
        items = [ds[j] for j in range(i, min(i + 32, len(ds)))]
        pred = pn.net(normalize(torch.stack([it["crop"] for it in items])))["primitives"].numpy()
        for it, p in zip(items, pred, strict=True):
            gt = it["primitives"].numpy()
            for a in range(3):
                out[a].append(structural_similarity(gt[a].transpose(1, 2, 0), p[a].transpose(1, 2, 0),
                                                    channel_axis=2, data_range=1.0))
    return [float(np.mean(v)) for v in out]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=REPO / "benchmarks" / "learning.yaml")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "learning")
    ap.add_argument("--report", type=Path, default=REPO / "benchmarks" / "results" / "learning.md")
    args = ap.parse_args()
    cfg = load_config(args.config)
    out: Path = args.out
    demo_rep = D.run(cfg, out)  # its stages include the every-axis RGB run (D.FULL): sigma_o is calibrated
    data, run = out / D.DATASET, out / "run"
    scores = {m: json.loads((out / "eval" / m / "scores.json").read_text()) for _, m in METHODS}
    full_csv = D.result_path(out, D.FULL)
    ests = bop.read_results(full_csv)
    unc = bop.read_uncertainty(bop.uncertainty_path(full_csv), ests)
    calib = per_object_calibration(data, ests, unc, cfg.objects, out / "calibration-full")
    objects = {}
    for o in cfg.objects:
        c = calib[o]
        kp = np.array([r["keypoint_error_px"] for r in c.get("estimates", [])], float).reshape(-1, 3)
        cal = json.loads((run / f"obj_{o:06d}" / "calibration.json").read_text())
        objects[o] = {
            **train_log(run, o),
            "sigma_o": cal["sigma_o"],  # null = every axis
            "ssim": primitive_ssim(data, run, o),
            "kp_median_px": [float(np.median(kp[:, a])) if len(kp) else None for a in range(3)],
            "spearman_kp": [None if s is None else s["rho"] for s in c.get("spearman_keypoint", [None] * 3)],
            "spearman_add": None if not c.get("spearman_add") else c["spearman_add"]["rho"],
            # the same on the sigma_o calibration's held-out crops (its source and split)
            "spearman_kp_heldout": cal.get("spearman", [None] * 3),
            "calibration": f"{cal.get('n')} {cal.get('source', 'online')} crops of {cal.get('split', '?')}",
            "scores": {m: {k: scores[m].get("per_object", {}).get(str(o), {}).get(k) for k, _ in SCORES}
                       for _, m in METHODS},
            "matched": c.get("n_matched", 0),
        }
    text = report(cfg, demo_rep, objects)
    print(text)
    write_text(args.report, text)
    bop.write_json(args.report.with_suffix(".json"), {"scale": demo_rep["scale"], "objects": {
        str(o): v for o, v in objects.items()}})
    print(f"wrote {args.report} and {args.report.with_suffix('.json')}")


def _f(v: float | None, fmt: str = ".3f") -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, fmt)


def _seed(v: dict) -> str:
    """The chosen seed, and each start's score: '2 (0: 9.1, 1: 10.3, 2: 7.2)'."""
    starts = ", ".join(f"{r['seed']}: {_f(r['kp_err_px'], '.1f')}" for r in v.get("starts", []))
    return f"{v.get('seed', '-')}" + (f" ({starts})" if starts else "")


def bars(objects: dict) -> list[tuple[str, bool]]:
    """The issue's bars (#13, item 3) on the measured figures."""
    out = []
    o10, o5 = objects.get(10), objects.get(5)
    if o10:
        s = o10["scores"]
        out += [("obj 10: primitive SSIM >= 0.5 on every axis", min(o10["ssim"]) >= 0.5),
                ("obj 10: median keypoint error <= 4 px", max(v or 1e9 for v in o10["kp_median_px"]) <= 4),
                ("obj 10: RGB single-view AR >= 0.30", (s["prima6drgb"]["bop19_average_recall"] or 0) >= 0.30),
                ("obj 10: RGB single-view ADD(-S) >= 0.20", (s["prima6drgb"]["add_s_accuracy_0.1d"] or 0) >= 0.20),
                ("obj 10: RGB-D (ICP) single-view AR >= 0.60",
                 (s["prima6drgbd"]["bop19_average_recall"] or 0) >= 0.60),
                ("obj 10: Spearman(sigma, keypoint error) >= 0.4 on every axis",
                 min(v if v is not None else -1 for v in o10["spearman_kp"]) >= 0.4)]
    if o5:
        s = o5["scores"]
        out.append(("obj 5: valid-axis AR > full-axis AR at the default sigma_o",
                    (s["prima6drgb"]["bop19_average_recall"] or 0) > (s[D.FULL]["bop19_average_recall"] or 0)))
    for o, v in objects.items():
        s = v["scores"]
        out.append((f"obj {o}: RGB graph AR > RGB single-view AR",
                    (s["slamrgb"]["bop19_average_recall"] or 0) > (s["prima6drgb"]["bop19_average_recall"] or 0)))
    return out


def report(cfg, demo_rep: dict, objects: dict) -> str:
    lines = ["# Learning on a CPU (benchmarks/learning.py)", "",
             f"**Scale:** {demo_rep['scale']}.", "",
             ("Test: rendered robot scans never seen in training, GT detections. Scores per object. 'rho on "
              "the calibration crops': sigma against keypoint error on the held-out crops sigma_o was "
              "calibrated on (model/calibrate.py; "
              + "; ".join(f"obj {o}: {v['calibration']}" for o, v in objects.items()) + ")."), ""]
    head = ["object", "minutes", "epochs (steps)", "seed (starts: kp err px)", "sigma_o (- = every axis)", "SSIM x/y/z", "kp err x/y/z px", "rho(sigma, kp err) x/y/z",
            "rho on the calibration crops x/y/z", "rho(norm sigma_valid, ADD(-S))"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for o, v in objects.items():
        lines.append(f"| {o} | {v['train_minutes']:.1f} | {v['epochs']} ({v['steps']}) | {_seed(v)} | "
                     + f"{_f(v['sigma_o'], '.3g')} | "
                     + "/".join(_f(x, ".2f") for x in v["ssim"]) + " | "
                     + "/".join(_f(x, ".1f") for x in v["kp_median_px"]) + " | "
                     + "/".join(_f(x, ".2f") for x in v["spearman_kp"]) + " | "
                     + "/".join(_f(x, ".2f") for x in v.get("spearman_kp_heldout", [None] * 3))
                     + f" | {_f(v['spearman_add'], '.2f')} |")
    lines += ["", "| object | method | " + " | ".join(h for _, h in SCORES) + " |", "|" + "---|" * (2 + len(SCORES))]
    for o, v in objects.items():
        for label, m in METHODS:
            lines.append(f"| {o} | {label} | " + " | ".join(_f(v["scores"][m][k]) for k, _ in SCORES) + " |")
    lines += ["", "## The bars of issue #13", ""]
    lines += [f"- {'PASS' if ok else 'FAIL'}: {name}" for name, ok in bars(objects)]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
