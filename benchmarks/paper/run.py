"""PrimA6D++'s analyses (RA-L 2022) on synthetic data, from one command, to a Markdown report.

    python benchmarks/paper/run.py [--config benchmarks/paper/cpu.yaml] [--out out/paper]

The config is a ``prima6d demo`` config (configs/demo/*.yaml format): ``cpu.yaml`` fits
this 2-core machine, ``gpu.yaml`` is the larger run for a CUDA machine. Steps:

1. the demo's stages (render, scan, train, predict RGB / RGB + ICP, slam refine, evaluate),
   see ``prima6d/demo.py``; a second run reuses what is complete; the demo's RGB views
   with every axis (``prima6dfull``, or its main RGB run when ``model.sigma_o`` is .inf)
   are the full-axis run;
2. valid axis: the demo's own (at the calibrated or configured sigma_o), and ``model
   predict --sigma-o S`` (Algorithm 1) at the paper's S = 0.4 and at the network's median
   per-axis sigma, scored against the full-axis run (full vs valid table);
3. Fig. 7 per object (an asymmetric and a symmetric one): per-axis sigma vs keypoint error
   (px) and ||sigma_valid|| vs ADD(-S) error (mm), Spearman rho, from the full-axis results
   (every estimate has all three sigmas) with ``evaluation.calibration.analyze``;
4. Fig. 8: the sigma_o sweep 0..0.6 (AR_mssd/AR_mspd of Algorithm 1 + PnP re-run on the
   sidecar per sigma_o), per object, same source;
5. Tables II/III in kind: single view vs graph optimization (slam refine), with and without
   ICP, the demo's table.

Writes OUT/paper.md with the plots beside it (OUT/plots/) and OUT/paper.json (beside the
demo's own report.md of the same folder). The scale
(images, epochs, wall time) is written next to every number.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from evaluation import bop
from evaluation import calibration as C
from evaluation.bop.atomic import write_text
from prima6d import demo as D
from prima6d.config import load_config

KEYS = D.COLUMNS  # the demo table's columns


def valid_axis(cfg, out: Path, name: str, sigma_o: float) -> tuple[dict, float]:
    """Predict with keypoint selection at ``sigma_o`` and score it (the demo's predict and
    evaluate stages, reused when their outputs exist); returns (scores, seconds)."""
    secs = 0.0
    for st in (D.predict_stage(cfg, out, name, sigma_o), D.evaluate_stage(cfg, out, name)):
        if not all(p.exists() for p in st.outputs):
            print("  $ " + " ".join(st.argv), flush=True)
            secs += D.execute(st)
    return json.loads((out / "eval" / name / "scores.json").read_text()), secs


def sweep_values(sigmas: list) -> list[float]:
    """The paper's sigma_o grid 0..0.6, plus the deciles of this network's own per-axis sigmas
    (rounded to 2 significant digits): a briefly trained network's sigmas lie far above 0.6,
    where the paper's grid alone keeps no axis."""
    s = np.asarray(sigmas, float).ravel()
    s = s[np.isfinite(s)]
    q = [float(f"{v:.2g}") for v in np.quantile(s, np.linspace(0.1, 1.0, 10)) * 1.0001] if len(s) else []
    return sorted({*map(float, C.SIGMA_O_VALUES), *q})


def per_object_calibration(data: Path, ests: list[bop.Estimate], unc: list[bop.Uncertainty], obj_ids: list[int],
                           out: Path) -> dict[int, dict]:
    """Fig. 7 and Fig. 8 per object: evaluation.calibration.analyze on that object's estimates
    (``ests`` and their sidecar records ``unc``)."""
    res = {}
    targets = bop.read_targets(bop.targets_path(data, "test"))
    for o in obj_ids:
        idx = [i for i, e in enumerate(ests) if e.obj_id == o]
        if not idx:
            res[o] = {"n": 0}
            continue
        odir = out / f"obj_{o:06d}"
        path = odir / "calibration.json"
        if not path.is_file():
            # this object's targets only, so that the sweep's recalls are the object's own
            bop.write_targets(odir / "targets.json", [t for t in targets if t.obj_id == o])
            C.analyze(data, [ests[i] for i in idx], [unc[i] for i in idx], out_dir=odir, split="test",
                      sigma_o_values=sweep_values([unc[i].sigma for i in idx]), targets_file=odir / "targets.json")
        res[o] = json.loads(path.read_text())
    return res


def _rho(c: dict | None) -> str:
    return "-" if not c else f"{c['rho']:.2f} (p {c['p_value']:.2g}, n {c['n']})"


def _f(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def write_report(cfg, out: Path, demo_rep: dict, axes_rows: list[tuple[str, dict]], calib: dict[int, dict],
                 symmetry: dict[int, str], seconds: float) -> str:
    scale = demo_rep["scale"].rsplit(";", 1)[0] + f"; wall time of all stages {seconds / 60:.1f} min"
    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    lines = [f"# PrimA6D++ analyses on synthetic data ({out.name})", "",
             (f"**Scale of every number below:** {scale}. Test data: {cfg.scans.scenes} rendered robot scans "
             f"x {cfg.scans.frames} frames of objects {', '.join(map(str, cfg.objects))} with BOP19 targets; "
             f"detections from {'the GT visible masks' if cfg.model.detections == 'gt' else 'the segnet'}."),
             "", ("The paper trains on ~100K images per object for 220 epochs on a GPU; compare the trends, "
             "not the absolute values, and read the discussion at the end."), ""]
    lines += ["## Fig. 7: uncertainty against error (full-axis estimates)", "",
              ("| object | symmetry | n | rho(sigma_x, kp err x) | rho(sigma_y, kp err y) | rho(sigma_z, kp err z) "
              "| rho(norm sigma_valid, ADD(-S)) | mean kp err x/y/z px | mean ADD(-S) mm |"), "|" + "---|" * 9]
    for o, c in calib.items():
        if not c.get("n_matched"):
            lines.append(f"| {o} | {symmetry[o]} | 0 | - | - | - | - | - | - |")
            continue
        kp = "/".join("-" if v is None else f"{v:.1f}" for v in c["mean_keypoint_error_px"])
        lines.append(f"| {o} | {symmetry[o]} | {c['n_matched']} | "
                     + " | ".join(_rho(s) for s in c["spearman_keypoint"])
                     + f" | {_rho(c['spearman_add'])} | {kp} | {_f(c['mean_add_error_mm'])} |")
        for name in ("keypoint_error_vs_sigma.png", "add_error_vs_sigma_norm.png"):
            shutil.copy(out / "calibration" / f"obj_{o:06d}" / name, plots / f"obj{o}_{name}")
    lines += ["", *(f"![obj {o} {n}](plots/obj{o}_{n})" for o in calib if calib[o].get("n_matched")
                    for n in ("keypoint_error_vs_sigma.png", "add_error_vs_sigma_norm.png")), ""]
    lines += [("## Fig. 8: the sigma_o sweep (Algorithm 1 + PnP per sigma_o; AR = mean of BOP19 AR_mssd and "
              "AR_mspd)"), "", ("The paper's grid 0..0.6, then the deciles of this network's per-axis sigmas "
              "(its own scale). 'kept': estimates with at least one valid axis."), ""]
    for o, c in calib.items():
        if not c.get("sweep"):
            continue
        sw = c["sweep"]
        lines += [f"Object {o} ({symmetry[o]}):", "", "| sigma_o | " + " | ".join(f"{p['sigma_o']:g}" for p in sw)
                  + " |", "|" + "---|" * (1 + len(sw)),
                  "| AR | " + " | ".join("-" if p["ar"] is None else f"{p['ar']:.3f}" for p in sw) + " |",
                  "| kept | " + " | ".join(str(p["n_kept"]) for p in sw) + " |", ""]
        shutil.copy(out / "calibration" / f"obj_{o:06d}" / "sigma_o_sweep.png", plots / f"obj{o}_sigma_o_sweep.png")
    lines += ["", *(f"![obj {o} sweep](plots/obj{o}_sigma_o_sweep.png)" for o in calib if calib[o].get("sweep")), ""]
    lines += ["## Full axis vs valid axis (keypoint selection, Algorithm 1), single view, RGB", "",
              ("Valid axis at the paper's sigma_o = 0.4 and at this network's median per-axis sigma on the "
              "test crops (a threshold on its own scale; no ground truth used to choose it)."), "",
              "| axes | " + " | ".join(h for _, h in KEYS) + " | estimates |", "|" + "---|" * (len(KEYS) + 2)]
    for name, s in axes_rows:
        lines.append(f"| {name} | " + " | ".join(_f(s.get(k)) for k, _ in KEYS)
                     + f" | {s.get('estimates_count')}/{s.get('targets_count')} |")
    lines += ["", "## Tables II/III in kind: single view vs graph optimization, with and without ICP", "",
              demo_rep["table"].split("\n\n", 1)[1], ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=REPO / "benchmarks" / "paper" / "cpu.yaml")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "paper")
    ap.add_argument("--discussion", type=Path, default=None,
                    help="Markdown file appended to the report (what the numbers mean, written after a run).")
    args = ap.parse_args()
    cfg = load_config(args.config)
    out: Path = args.out
    demo_rep = D.run(cfg, out)
    every = D.every_axis_method(cfg)
    main_csv = D.result_path(out, every)
    ests = bop.read_results(main_csv)
    unc = bop.read_uncertainty(bop.uncertainty_path(main_csv), ests)
    med = float(np.median([u.sigma for u in unc]))  # no ground truth involved
    secs = 0.0
    axes_rows = [("full (sigma_o = inf)", json.loads((out / "eval" / every / "scores.json").read_text()))]
    if D.full_axis_run(cfg):  # the demo's own valid-axis run
        cals = [out / "run" / f"obj_{o:06d}" / "calibration.json" for o in cfg.objects]
        splits = sorted({json.loads(p.read_text()).get("split", "?") for p in cals if p.is_file()})
        so = (f"calibrated on {', '.join(splits) or 'nothing (0.4)'}" if cfg.model.sigma_o is None
              else f"{cfg.model.sigma_o:g}")
        axes_rows.append((f"valid, sigma_o {so} (the demo's)",
                          json.loads((out / "eval" / "prima6drgb" / "scores.json").read_text())))
    for name, sigma_o, label in (("prima6dvalidpaper", 0.4, "valid, sigma_o 0.4 (paper)"),
                                 ("prima6dvalidmedian", med, f"valid, sigma_o {med:.3g} (median sigma)")):
        scores, t = valid_axis(cfg, out, name, sigma_o)
        axes_rows.append((label, scores))
        secs += t
    data = out / D.DATASET
    calib = per_object_calibration(data, ests, unc, cfg.objects, out / "calibration")
    infos = bop.read_models_info(data / "models" / "models_info.json")
    symmetry = {o: ("continuous" if len(infos[o].symmetries_continuous) else
                    "discrete" if len(infos[o].symmetries_discrete) else "none") for o in cfg.objects}
    seconds = demo_rep["seconds"] + secs
    text = write_report(cfg, out, demo_rep, axes_rows, calib, symmetry, seconds)
    if args.discussion and args.discussion.is_file():
        text += "\n" + args.discussion.read_text()
    write_text(out / "paper.md", text)
    bop.write_json(out / "paper.json", {"scale": demo_rep["scale"], "axes": dict(axes_rows), "table": demo_rep["rows"],
                                        "calibration": {str(o): {k: c.get(k) for k in (
                                            "n_matched", "spearman_keypoint", "spearman_add",
                                            "mean_keypoint_error_px", "mean_add_error_mm", "sweep")}
                                            for o, c in calib.items()}})
    print(f"wrote {out / 'paper.md'} and {out / 'paper.json'}")


if __name__ == "__main__":
    main()
