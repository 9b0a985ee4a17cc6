"""Single view vs graph optimization on a rendered robot scan, scored by ``evaluate``.

    python benchmarks/scan_refine.py [--weights out/bench-model/run] [--out out/bench-scan]
                                     [--objects 10,5] [--frames 12]

1. ``datagen scan``: one Franka Panda scan of the built-in objects (configs/datagen/demo-train.yaml).
2. Simulated single-view measurements of that scan (``slam simulate --data SCAN``: 3 deg /
   6 mm noise, symmetric flips, noisy joint readings), and, when ``--weights`` names a
   ``model train`` run, the model's own predictions (``model predict --detections gt``).
3. ``slam refine`` (iSAM2) of each, then ``evaluate --metric bop,add`` of the single-view
   and the refined results on the same targets, and the jitter report.

Every stage reuses what an earlier run left in --out. The scale is printed with the numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
KEYS = ("bop19_average_recall", "bop19_average_recall_vsd", "bop19_average_recall_mssd",
        "bop19_average_recall_mspd", "add_s_accuracy_0.1d")


def _sh(*args: str) -> tuple[float, str]:
    t0 = time.perf_counter()
    r = subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, check=False)
    if r.returncode != 0:
        sys.exit(f"{' '.join(args)} failed:\n{r.stderr[-3000:]}")
    return time.perf_counter() - t0, r.stdout


def _score(data: Path, split: str, csv: Path, out: Path) -> dict:
    if not (out / "scores.json").is_file():
        _sh("evaluate", "--metric", "bop,add", "--dataset", str(data), "--split", split, "--results", str(csv),
            "--out", str(out))
    return json.loads((out / "scores.json").read_text())


def _jitter(path: Path) -> dict:
    """Median over landmarks of the world-pose spread over the frames: before (single views),
    after (the refined output) and online (iSAM2's estimate after each frame)."""
    return json.loads(path.read_text())["summary"]


def _fmt(j: dict, key: str) -> str:
    d = j.get(key)
    if d is None:
        return "-"
    r = d["rot_deg"]
    return f"{d['trans_mm']:.1f} mm / " + ("-" if r is None else f"{r:.2f} deg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=REPO / "out" / "bench-scan")
    ap.add_argument("--run", type=Path, default=REPO / "out" / "bench-model" / "run")
    ap.add_argument("--obj-ids", default="10,5")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--sigma-o", default="0.4", help="model-valid rows; model-full accepts every axis")
    args = ap.parse_args()
    out: Path = args.out
    scan = out / "scan"
    ids = [a for o in args.obj_ids.split(",") for a in ("--obj-ids", o)]
    t_scan, _ = _sh("datagen", "scan", "--objects", "builtin", *ids, "--dataset", str(scan), "--scenes", "1",
                    "--frames", str(args.frames), "--config", str(REPO / "configs" / "datagen" / "demo-train.yaml"),
                    "--seed", "7", "--resume")
    sources: dict[str, tuple[Path, Path]] = {}
    sim = out / "sim"
    if not sim.is_dir():
        _sh("slam", "simulate", "--dataset", str(scan), "--out", str(sim), "--seed", "3")
    sim_csv = next(sim.glob("sim_*-test.csv"))
    sources["simulated"] = (sim, sim_csv)
    empty = []
    if (args.run / "run.json").is_file():
        for name, sigma_o in (("model-valid", args.sigma_o), ("model-full", "1e9")):
            pred = out / f"prima6d{name.replace('-', '')}_scan-test.csv"
            if not pred.is_file():
                _sh("model", "predict", "--dataset", str(scan), "--split", "test", "--run", str(args.run),
                    "--out", str(pred), "--detections", "gt", "--sigma-o", sigma_o)
            if len(pred.read_text().splitlines()) > 1:
                sources[name] = (scan, pred)
            else:
                empty.append(f"{name} (sigma_o {sigma_o}): no estimate, no axis valid")
    print(f"scale: 1 scan of {args.frames} frames (objects {args.obj_ids}), rendered in {t_scan:.0f} s; "
          f"model: {args.run if (args.run / 'run.json').is_file() else 'none'}")
    for e in empty:
        print(f"  {e}")
    print(f"{'measurements':<12} {'stage':<12} " + " ".join(f"{k.replace('bop19_average_recall', 'AR'):>10}"
                                                     for k in KEYS) + "  jitter t/r before -> after")
    report = {}
    for name, (data, csv) in sources.items():
        refined = out / f"refined{name}_scan-test.csv"
        if not refined.is_file():
            _sh("slam", "refine", "--dataset", str(data), "--split", "test", "--results", str(csv), "--out",
                str(refined), "--quiet")
        # scored against the rendered scan (its depth serves VSD; the simulation copies its GT)
        single = _score(scan, "test", csv, out / f"eval-{name}-single")
        graph = _score(scan, "test", refined, out / f"eval-{name}-refined")
        jit = _jitter(refined.with_name(refined.stem + ".jitter.json"))
        report[name] = {"single": {k: single[k] for k in KEYS}, "refined": {k: graph[k] for k in KEYS},
                        "jitter_median": jit}
        for stage, s in (("single view", single), ("graph", graph)):
            j = (f"  {_fmt(jit, 'before')} -> {_fmt(jit, 'after')} (online {_fmt(jit, 'online')})"
                 if stage == "graph" else "")
            print(f"{name:<12} {stage:<12} " + " ".join(f"{s[k]:>10.3f}" for k in KEYS) + j)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {out / 'report.json'}")


if __name__ == "__main__":
    main()
