"""Speed of the BOP24 6D-detection mAP (``evaluate --metric bop24``) against bop_toolkit's pipeline.

Input: the real LM-O sample (../shared/datasets/lmo-dev: 8 models, 20 test images of
scene 2) with its ``scene_gt_info.json`` computed by ``datagen gtinfo`` (real depth for
image 3, a z-buffer of the GT elsewhere), the scene copied ``--copies`` times as scenes
1..N, every image a BOP24 target; per GT instance 0-3 estimates (GT perturbed by 0.2 % to
40 % of the diameter, the symmetric twin for objects 10 and 11, duplicates), 0-3 false
positives per image, random scores, and one image per scene over the toolkit's cap of
100 estimates.

- ours: ``evaluation.bop24.evaluate`` (MSSD on the convex hull, compiled MSSD/MSPD, one
  MSSD for the normalized and the mm variants, vectorized matching and AP), in one
  process: "cold" loads the models in each run (as the toolkit must), "warm" has them.
- toolkit: a module given with ``--toolkit FILE`` exposing
  ``eval_bop24(dataset_dir, results_csv, eval_dir) -> (scores, per_object)``: a
  line-by-line reconstruction of bop_toolkit's ``scripts/eval_bop24_pose.py`` (with
  ``eval_calc_errors.py`` and ``eval_calc_scores.py`` in detection mode, their JSON files
  in between), or a wrapper around a real checkout. bop_toolkit is not installable beside
  numpy 2, so it lives outside this repository; without ``--toolkit`` that column is
  skipped. The real scripts are slower still: they start a Python process per error type
  and per threshold and load the models once per error type.

Both run in the same process on the same files (ours also with ``--workers`` forked
processes over scenes); medians over ``--repeats`` runs; the scores of the two are
compared value by value. Writes ``--out``.md and .json.
Usage: python benchmarks/bop24_speed.py [--toolkit /path/oracle.py] [--copies 5]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from evaluation import bop, bop19, bop24
from evaluation.bop.atomic import write_text

LMO = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "lmo-dev"
RESULTS = Path(__file__).resolve().parent / "results"


def build(root: Path, copies: int, seed: int = 0) -> tuple[Path, int]:
    """Write the dataset and the results file under root; return (results path, estimates)."""
    from datagen.gtinfo import write_gt_info

    root.mkdir(parents=True)
    (root / "models").symlink_to(LMO / "models")
    shutil.copy(LMO / "camera.json", root / "camera.json")
    src = bop.scene_dir(LMO, "test", 2)
    work = root / "gtinfo"
    wdir = bop.scene_dir(work, "test", 2)
    wdir.mkdir(parents=True)
    (work / "models").symlink_to(LMO / "models")
    shutil.copy(LMO / "camera.json", work / "camera.json")
    for f in ("scene_gt.json", "scene_camera.json"):
        shutil.copy(src / f, wdir / f)
    shutil.copytree(src / "depth", wdir / "depth")
    write_gt_info(work, "test")
    infos = bop.read_models_info(LMO / "models" / "models_info.json")
    gt = bop.read_scene_gt(src / "scene_gt.json")
    rng = np.random.default_rng(seed)
    ests, images = [], []
    for s in range(1, copies + 1):
        sdir = bop.scene_dir(root, "test", s)
        sdir.mkdir(parents=True)
        for f in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json"):
            shutil.copy((wdir if f == "scene_gt_info.json" else src) / f, sdir / f)
        for im, gs in sorted(gt.items()):
            images.append((s, im))
            t_img = float(rng.uniform(0.05, 0.5))
            for g in gs:
                d = infos[g.obj_id].diameter
                if rng.uniform() < 0.1:
                    continue  # missed
                for _ in range(1 + (rng.uniform() < 0.3) + (rng.uniform() < 0.1)):  # duplicates
                    scale = rng.choice([0.002, 0.02, 0.06, 0.15, 0.4])
                    R = Rotation.from_rotvec(rng.normal(0, scale * 1.5, 3)).as_matrix() @ g.R
                    if g.obj_id in (10, 11) and rng.uniform() < 0.3:
                        R = R @ infos[g.obj_id].symmetries_discrete[0][:3, :3]
                    ests.append(bop.Estimate(s, im, g.obj_id, float(rng.uniform()), R,
                                             g.t + rng.normal(0, scale * d / 2, 3), t_img))
            for _ in range(int(rng.integers(0, 4))):  # false positives
                t = np.array([rng.uniform(-200, 200), rng.uniform(-150, 150), rng.uniform(700, 1200)])
                ests.append(bop.Estimate(s, im, int(rng.choice(sorted(infos))), float(rng.uniform()),
                                         Rotation.random(random_state=int(rng.integers(1e9))).as_matrix(), t, t_img))
        im0 = sorted(gt)[s % len(gt)]  # over the cap of 100 estimates per image
        t0 = next(e.time for e in ests if (e.scene_id, e.im_id) == (s, im0))
        for k in range(110):
            g = gt[im0][k % len(gt[im0])]
            R = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix() @ g.R
            ests.append(bop.Estimate(s, im0, g.obj_id, float(rng.uniform()), R, g.t + rng.normal(0, 5, 3), t0))
    rng.shuffle(ests)
    shutil.rmtree(work)
    bop.write_targets_bop24(bop.targets_path(root, "test", protocol="bop24"), images)
    res = root / "bench_lmo-test.csv"  # the toolkit takes the dataset name (cap) from the file name
    bop.write_results(res, ests)
    return res, len(ests)


def _load(path: str):
    spec = importlib.util.spec_from_file_location("bop24_toolkit_reference", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--toolkit", help="module with eval_bop24(dataset_dir, results_csv, eval_dir)")
    ap.add_argument("--copies", type=int, default=5, help="copies of the 20-image LM-O scene")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2, help="also time ours with this many processes (0: skip)")
    ap.add_argument("--out", default=str(RESULTS / "bop24_speed"), help="report path without suffix")
    a = ap.parse_args()
    tk = _load(a.toolkit) if a.toolkit and Path(a.toolkit).is_file() else None
    if a.toolkit and tk is None:
        print(f"--toolkit {a.toolkit} not found: the toolkit column is skipped")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "lmo"
        t = time.perf_counter()
        res, n = build(root, a.copies)
        n_img = 20 * a.copies
        print(f"built {n_img} images, {n} estimates in {time.perf_counter() - t:.1f} s")
        bop24.evaluate(root, res)  # JIT caches, page cache
        cold, warm, par, ref = [], [], [], []
        for _ in range(a.repeats):
            bop19._PROCESS_STATE.clear()
            t = time.perf_counter()
            ours = bop24.evaluate(root, res)
            cold.append(time.perf_counter() - t)
            t = time.perf_counter()
            bop24.evaluate(root, res)
            warm.append(time.perf_counter() - t)
            if a.workers > 1:
                bop19._PROCESS_STATE.clear()
                t = time.perf_counter()
                bop24.evaluate(root, res, workers=a.workers)
                par.append(time.perf_counter() - t)
            if tk is not None:
                ev = Path(tmp) / "eval"
                shutil.rmtree(ev, ignore_errors=True)
                t = time.perf_counter()
                theirs, _ = tk.eval_bop24(str(root), str(res), str(ev))
                ref.append(time.perf_counter() - t)
    load = os.getloadavg()[0]  # other work on the machine slows both columns alike
    c, w = statistics.median(cold), statistics.median(warm)
    report = {"images": n_img, "estimates": n, "repeats": a.repeats, "cpus": os.cpu_count(),
              "machine": platform.processor() or platform.machine(), "load_average_1min": load, "ours_cold_s": cold, "ours_warm_s": warm,
              "scores": {k: v for k, v in ours.scores.items()}}
    lines = [f"# BOP24 6D-detection mAP: speed (`benchmarks/bop24_speed.py --copies {a.copies}`)", "",
             (f"{n_img} images (the 20 real LM-O images x {a.copies} scenes), {n} estimates, 8 objects, "
              f"{os.cpu_count()} CPUs (1-min load average {load:.1f} at the end), one process unless said, "
              f"medians of {a.repeats} runs."), "",
             "| implementation | seconds | estimates/s | vs toolkit |", "| --- | ---: | ---: | ---: |"]
    if ref:
        r = statistics.median(ref)
        diff = max(abs(float(theirs[k]) - ours.scores[k]) for k in theirs)
        report.update({"toolkit_s": ref, "ratio_cold": r / c, "ratio_warm": r / w, "max_abs_score_diff": diff})
        lines.append(f"| bop_toolkit pipeline (reconstruction, `--toolkit`) | {r:.2f} | {n / r:.0f} | 1.0x |")
    lines.append(f"| ours, models loaded in the run | {c:.2f} | {n / c:.0f} | "
                 + (f"{report['ratio_cold']:.1f}x |" if ref else "- |"))
    lines.append(f"| ours, models already loaded | {w:.2f} | {n / w:.0f} | "
                 + (f"{report['ratio_warm']:.1f}x |" if ref else "- |"))
    if par:
        p = statistics.median(par)
        report.update({"workers": a.workers, "ours_workers_s": par})
        lines.append(f"| ours, {a.workers} processes over the {a.copies} scenes, models loaded in the run | {p:.2f} | "
                     f"{n / p:.0f} | " + (f"{r / p:.1f}x |" if ref else "- |"))
    lines += ["", "Scores (ours): " + ", ".join(f"`{k}` {v:.6f}" for k, v in ours.scores.items()) + "."]
    if ref:
        lines.append(f"Max |ours - toolkit| over these scores: {report['max_abs_score_diff']:.3g}.")
        lines += ["", ("The toolkit column runs a line-by-line reconstruction of bop_toolkit's `eval_bop24_pose.py` "
                       "(its `eval_calc_errors.py` and `eval_calc_scores.py` steps, their JSON files in between, the "
                       "models loaded by `inout.load_ply` in each errors step) in this process; the real scripts also "
                       "start a Python process per error type and per threshold (33 in all), not counted here.")]
    else:
        lines.append("The toolkit column was skipped (no `--toolkit`).")
    if par:
        lines += ["", ("The processes row includes starting the process pool; with few scenes on a machine "
                       "that other work keeps busy it need not beat one process.")]
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(a.out)
    bop.write_json(out.with_suffix(".json"), report)
    write_text(out.with_suffix(".md"), text)
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
