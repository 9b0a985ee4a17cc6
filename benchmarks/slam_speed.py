"""Object-SLAM speed and accuracy on simulated Panda scans (20 objects, 300 frames).

1. Speed: iSAM2 update latency per frame (median, 95th percentile; target median
   <= 5 ms) and the batch Levenberg-Marquardt time over the whole sequence. Baseline
   in the same process: a batch LM re-solve of the graph so far at a few frames (what
   a real-time system without iSAM2 would run each frame), as a ratio to the iSAM2
   update at the same frames.
2. Accuracy before (single-view) and after refinement, per estimate in the camera
   frame as ``evaluate`` sees it: centre translation error (mm), rotation error over
   the constrained axes (deg; see slam.metrics) and ADD(-S) (evaluation.errors, on
   synthetic model points), with the fraction of ADD(-S) < 0.1 diameter. Two noise
   settings: Gaussian, and 5 % outliers (30 deg, 30 mm) with and without the Cauchy
   kernel.

Medians over ``--runs`` simulated scenes (different seeds).

    python benchmarks/slam_speed.py [--runs 3] [--objects 20] [--frames 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from evaluation.errors import add, adds
from evaluation.geometry.transforms import inv_T, make_T
from slam import graph as G
from slam import simulate as S
from slam.association import associate
from slam.config import load_config
from slam.metrics import pose_errors
from slam.solve import refine_sequence, resolve_forms


def accuracy(scene: S.SimScene, res, infos, forms, pts) -> tuple[np.ndarray, np.ndarray, int]:
    """Per estimate [te mm, re deg, ADD(-S) mm, ADD(-S) < 0.1 d] before (every detection)
    and after (every frame x the landmark with the most views of each true instance),
    camera frame; and the number of extra (spurious) landmarks."""
    before, after = [], []
    for k, (f, tr) in enumerate(zip(scene.frames, scene.truth)):
        T_cw = inv_T(scene.T_wc_true[k])
        for d, j in zip(f.measurements, tr):
            before.append(_err(forms[d.obj_id], infos[d.obj_id], pts[d.obj_id], d.R, d.t, T_cw @ scene.T_wm[j]))
    match = S.match_landmarks(scene, res.observations)
    main = {}  # per true instance its landmark with the most views (the top score, as BOP ranks)
    for lm in res.landmarks:
        j = match[lm.index]
        if j not in main or lm.n_obs > main[j].n_obs:
            main[j] = lm
    for k in range(len(scene.frames)):
        T_cw = inv_T(scene.T_wc_true[k])
        C_inv = inv_T(res.cameras[k])
        for j, lm in main.items():
            T = C_inv @ make_T(lm.R, lm.t)
            after.append(_err(lm.form, infos[lm.obj_id], pts[lm.obj_id], T[:3, :3], T[:3, 3], T_cw @ scene.T_wm[j]))
    return np.array(before), np.array(after), len(res.landmarks) - len(main)


def _err(form, info, pts, R, t, T_gt) -> list[float]:
    te, re = pose_errors(form, R, t, T_gt[:3, :3], T_gt[:3, 3])
    fn = adds if info.is_symmetric else add
    e = float(fn(R, t, T_gt[:3, :3], T_gt[:3, 3], pts))
    return [te, np.nan if re is None else re, e, float(e < 0.1 * info.diameter)]


def batch_resolve_ms(scene: S.SimScene, forms, cfg, at: list[int]) -> dict[int, float]:
    """Wall time (ms) of a batch LM solve of the graph of frames 0..t, for t in ``at``."""
    landmarks: list = []
    graph, values = G.base_graph(cfg)
    out = {}
    for i, fr in enumerate(scene.frames):
        obs, _ = associate(landmarks, i, fr.T_wc, list(fr.measurements), forms, cfg.association.gate)
        g, v = G.frame_graph(i, fr.T_wc, fr.cov, obs, landmarks, cfg, scene.frames[i - 1].T_wc if i else None)
        graph.push_back(g)
        values.insert(v)
        if i in at:
            t0 = time.perf_counter()
            G.solve_batch(graph, values, cfg)
            out[i] = 1e3 * (time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--n-objects", type=int, default=20)
    ap.add_argument("--frames", type=int, default=300)
    a = ap.parse_args()
    infos = S.synthetic_infos()
    pts = {i: S.model_points(info) for i, info in infos.items()}
    gauss = S.SimConfig(joint_sigma_deg=0.02)
    outl = S.SimConfig(joint_sigma_deg=0.02, outlier_rate=0.05, outlier_deg=30.0, outlier_mm=30.0)
    at = sorted({a.frames // 4, a.frames // 2, a.frames - 1})
    speed = {"med": [], "p95": [], "max": [], "frame_med": [], "frame_p95": [], "finish": [], "batch": [],
             "isam_total": [], "ratio": []}
    acc: dict[str, list[np.ndarray]] = {}
    for run in range(a.runs):
        sc = S.synthetic_scene(np.random.default_rng([7, run]), a.n_objects, a.frames, gauss, infos=infos)
        cfg_i = load_config(None, **{"solver.mode": "isam2"})
        cfg_b = load_config(None, **{"solver.mode": "batch"})
        forms = resolve_forms(infos, sc.frames, cfg_i)
        r_i = refine_sequence(sc.frames, forms, cfg_i, track_online=False)
        t0 = time.perf_counter()
        r_b = refine_sequence(sc.frames, forms, cfg_b)
        speed["batch"].append(time.perf_counter() - t0)
        upd = 1e3 * r_i.update_times
        frame = 1e3 * r_i.frame_times[:-1]  # the last frame also holds the final updates
        speed["med"].append(np.median(upd))
        speed["p95"].append(np.percentile(upd, 95))
        speed["max"].append(upd.max())
        speed["frame_med"].append(np.median(frame))
        speed["frame_p95"].append(np.percentile(frame, 95))
        speed["finish"].append(1e3 * r_i.frame_times[-1] - upd[-1])
        speed["isam_total"].append(r_i.solve_time)
        base = batch_resolve_ms(sc, forms, cfg_b, at)
        speed["ratio"].append(np.median([base[t] / upd[t] for t in at]))
        b, af, n_extra = accuracy(sc, r_i, infos, forms, pts)
        acc.setdefault("gaussian: single-view", []).append(b.mean(axis=0))
        acc.setdefault("gaussian: iSAM2", []).append(np.r_[af.mean(axis=0), n_extra])
        acc.setdefault("gaussian: batch LM", []).append(np.r_[accuracy(sc, r_b, infos, forms, pts)[1].mean(axis=0),
                                                             n_extra])
        so = S.synthetic_scene(np.random.default_rng([8, run]), a.n_objects, a.frames, outl, infos=infos)
        for kernel in ("none", "cauchy"):
            cfg = load_config(None, **{"solver.mode": "isam2", "robust.kernel": kernel})
            r = refine_sequence(so.frames, resolve_forms(infos, so.frames, cfg), cfg, track_online=False)
            b, af, n_extra = accuracy(so, r, infos, resolve_forms(infos, so.frames, cfg), pts)
            if kernel == "none":
                acc.setdefault("5% outliers: single-view", []).append(np.nanmean(b, axis=0))
            acc.setdefault(f"5% outliers: iSAM2, {kernel} kernel", []).append(np.r_[np.nanmean(af, axis=0), n_extra])
        print(f"run {run + 1}/{a.runs}: iSAM2 median {speed['med'][-1]:.2f} ms, batch {speed['batch'][-1]:.2f} s",
              flush=True)
    med = {k: float(np.median(v)) for k, v in speed.items()}
    print(f"\n{a.n_objects} objects x {a.frames} frames, median of {a.runs} runs")
    print(f"{'iSAM2 update, median':<44}{med['med']:>10.2f} ms   (target <= 5 ms)")
    print(f"{'iSAM2 update, 95th percentile':<44}{med['p95']:>10.2f} ms")
    print(f"{'iSAM2 update, max':<44}{med['max']:>10.2f} ms")
    print(f"{'per frame incl. association + factors, median':<44}{med['frame_med']:>10.2f} ms")
    print(f"{'per frame incl. association + factors, p95':<44}{med['frame_p95']:>10.2f} ms")
    print(f"{'iSAM2 final convergence (after last frame)':<44}{med['finish']:>10.0f} ms")
    print(f"{'iSAM2 whole sequence (incl. final updates)':<44}{med['isam_total']:>10.2f} s")
    print(f"{'batch LM whole sequence':<44}{med['batch']:>10.2f} s")
    print(f"{'batch re-solve / iSAM2 update, same frame':<44}{med['ratio']:>10.1f} x   (frames {at})")
    print(f"\n{'accuracy (mean per estimate)':<40}{'te mm':>9}{'re deg':>9}{'ADD(-S) mm':>12}{'<0.1d':>8}"
          f"{'extra lm':>10}")
    for name, rows in acc.items():
        m = np.median(np.array(rows), axis=0)
        extra = f"{m[4]:>10.0f}" if len(m) > 4 else ""
        print(f"{name:<40}{m[0]:>9.2f}{m[1]:>9.2f}{m[2]:>12.2f}{m[3]:>8.3f}{extra}")
    print("te: centre translation; re: rotation over the constrained axes (axis forms: the axis only); "
          "extra lm: landmarks beyond the true instances (from outliers)")


if __name__ == "__main__":
    main()
