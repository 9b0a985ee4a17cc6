"""Sim-to-real check: train on synthetic renders of the real LM-O models, test on real LM-O.

    python benchmarks/lmo_real.py [--lmo ../shared/datasets/lmo-dev] [--obj-ids 1,8,10]
                                  [--scenes 80] [--config configs/model/cpu.yaml] [--minutes 14]
                                  [--out out/lmo-real]

1. ``datagen render --objects LMO`` with LM-O's models (vertex colours) and field of view
   (configs/datagen/lmo-train.yaml) -> OUT/synth/train_pbr;
2. ``model train`` (the CPU recipe by default) on those renders, ``--minutes`` per object
   (``train.max_minutes``: the cosine schedule runs over it) with one start and no sigma_o
   calibration (step 4 keeps every axis); with crops rendered on the fly (``data.source:
   online | mix``) the online camera, distances and elevations are those of
   configs/datagen/lmo-train.yaml's camera (``--set data.online.*``), and the renders of
   step 1 are their backgrounds (and, with mix, half of each batch);
3. a copy of the real test images with ``datagen gtinfo`` (visible masks and
   scene_gt_info from the GT poses and the real depth, as bop_toolkit's calc_gt_info),
   since the sample ships without them and GT detections need the visible boxes;
4. ``model predict --detections gt`` on the 20 real RGB images (no ICP: the check is RGB);
5. ``evaluate --metric mssd,mspd`` (BOP19 targets of the sample; no VSD: RGB only).

Prints AR_mssd, AR_mspd (and their mean) per object with the wall time of every stage.
Every stage reuses what an earlier run left in --out.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from evaluation.bop import targets_path, write_json
from prima6d.demo import Stage, console_script, execute


def real_copy(lmo: Path, dst: Path, obj_ids: list[int]) -> None:
    """The real test images with only the chosen objects' GT and targets (JSON rewritten,
    images linked), so that training, prediction and scoring cover the same objects."""
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(lmo, tmp, symlinks=True, copy_function=lambda s, d: Path(d).symlink_to(Path(s).resolve()),
                    ignore=shutil.ignore_patterns("*.json"))
    targets = targets_path(lmo, "test")
    for src in lmo.rglob("*.json"):
        rel = src.relative_to(lmo)
        obj = json.loads(src.read_text())
        if rel.name == "scene_gt.json":
            obj = {k: [g for g in v if g["obj_id"] in obj_ids] for k, v in obj.items()}
        elif src == targets:
            obj = [t for t in obj if t["obj_id"] in obj_ids]
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(json.dumps(obj))
    tmp.rename(dst)


def online_camera(model_config: Path) -> list[str]:
    """``--set`` overrides that give the online crop source LM-O's camera and distances (the
    camera block of configs/datagen/lmo-train.yaml); none when the config trains on the
    dataset only."""
    from datagen.config import load_config as datagen_config
    from datagen.pipeline import camera_matrix
    from model.config import load_config as load_model_config

    if load_model_config(model_config).data.source == "dataset":
        return []
    dc = datagen_config(REPO / "configs" / "datagen" / "lmo-train.yaml")
    width, height, K = camera_matrix(dc)
    sets = {"width": width, "height": height, "fx": float(K[0, 0]),
            "distance": list(dc.camera.distance), "elevation": list(dc.camera.elevation)}
    return [a for k, v in sets.items() for a in ("--set", f"data.online.{k}={json.dumps(v)}")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lmo", type=Path, default=REPO.parent / "shared" / "datasets" / "lmo-dev")
    ap.add_argument("--obj-ids", default="1,8,10", help="LM-O object ids (1 ape, 8 driller, 10 eggbox, ...)")
    ap.add_argument("--scenes", type=int, default=80, help="synthetic training scenes (5 images each)")
    ap.add_argument("--config", type=Path, default=REPO / "configs" / "model" / "cpu.yaml")
    ap.add_argument("--minutes", type=float, default=14, help="training minutes per object (train.max_minutes)")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "lmo-real")
    args = ap.parse_args()
    out: Path = args.out
    ids = [int(o) for o in args.obj_ids.split(",")]
    synth, real, run = out / "synth", out / "lmo", out / "run"
    csv, ev = out / "prima6d_lmo-test.csv", out / "eval"
    online = online_camera(args.config)
    # render, train and gtinfo (no outputs listed) always run and skip their own complete work;
    # predict and evaluate run when their outputs are missing
    stages = [
        Stage("datagen render", "", (console_script("datagen"), "render", "--objects", str(args.lmo),
                                     *[a for o in ids for a in ("--obj-ids", str(o))], "--dataset", str(synth),
                                     "--split", "train_pbr", "--scenes", str(args.scenes), "--config",
                                     str(REPO / "configs" / "datagen" / "lmo-train.yaml"), "--resume"), ()),
        Stage("model train", "", (console_script("model"), "train", "--dataset", str(synth), "--split", "train_pbr", "--run",
                                  str(run), "--obj-ids", args.obj_ids, "--config", str(args.config), "--no-segnet",
                                  "--resume", "--epochs", "1000", "--set", f"train.max_minutes={args.minutes:g}",
                                  "--set", "train.starts=1",  # 3 starts would add 30 % to the time
                                  "--set", "train.calibrate=0",  # predict keeps every axis: no held-out split
                                  *online), ()),
        Stage("datagen gtinfo", "", (console_script("datagen"), "gtinfo", "--dataset", str(real), "--split", "test"), ()),
        Stage("model predict", "", (console_script("model"), "predict", "--dataset", str(real), "--split", "test", "--run",
                                    str(run), "--out", str(csv), "--detections", "gt", "--sigma-o", "inf"), (csv,)),
        Stage("evaluate", "", (console_script("evaluate"), "--metric", "mssd,mspd", "--dataset", str(real), "--split", "test",
                               "--results", str(csv), "--out", str(ev)), (ev / "scores.json",)),
    ]
    times: dict[str, float] = {}
    for st in stages:
        if st.name == "datagen gtinfo" and not real.is_dir():
            real_copy(args.lmo, real, ids)
        if st.outputs and all(p.exists() for p in st.outputs):
            continue
        print("  $ " + " ".join(st.argv), flush=True)
        times[st.name] = execute(st)
    s = json.loads((ev / "scores.json").read_text())
    n_train = sum(1 for _ in (synth / "train_pbr").glob("*/rgb/*"))
    minutes = json.loads((run / "run.json").read_text())["config"]["train"]["max_minutes"]
    print(f"\nscale: {n_train} synthetic training images (objects {args.obj_ids}), {minutes:g} min per object "
          f"({args.config.name}); test: {len(list((real / 'test').glob('*/rgb/*')))} real LM-O images, "
          "GT detections, full axis (sigma_o inf), no ICP")
    print(f"{'obj':>5} {'AR_mssd':>8} {'AR_mspd':>8}")
    per = s.get("per_object", {})
    for o in ids:
        p = per.get(str(o), {})
        print(f"{o:>5} {p.get('bop19_average_recall_mssd', float('nan')):>8.3f} "
              f"{p.get('bop19_average_recall_mspd', float('nan')):>8.3f}")
    print(f"{'all':>5} {s['bop19_average_recall_mssd']:>8.3f} {s['bop19_average_recall_mspd']:>8.3f}")
    print("wall time (this run): " + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()))
    rep = {"scale": {"train_images": n_train, "minutes": minutes, "objects": ids}, "scores": {
        k: s[k] for k in ("bop19_average_recall_mssd", "bop19_average_recall_mspd")}, "per_object": per,
        "runs": []}
    path = out / "report.json"
    if path.is_file():  # the wall times of every run so far (a rerun's render/train only check their work)
        rep["runs"] = json.loads(path.read_text()).get("runs", [])
    rep["runs"].append({"seconds": times})
    write_json(path, rep)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
