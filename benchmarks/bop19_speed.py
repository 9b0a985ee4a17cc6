"""Speed of full BOP19 (VSD + MSSD + MSPD) against a straightforward per-pair loop.

Builds LM-O-like test scenes (the real LM-O models of ../shared/datasets/lmo-dev at
random poses, 640 x 480, depth rendered with a background plane and 2 % missing
pixels), one estimate per target (the GT perturbed by a few mm and degrees), then:

- fast: ``evaluation.bop19.evaluate`` (numba CPU rasterizer of only the region the
  object can cover, exact back-face culling of closed meshes, GT renders reused across
  estimates, convex-hull MSSD, fused MSPD), in one process and with --workers forked
  processes that inherit the loaded models;
- baseline: per estimate-GT pair two full-frame renders and a full-frame VSD, MSSD and
  MSPD over all model points, as bop_toolkit's eval_calc_errors does.

Both run in the same process on the same data; the baseline on a subset (per-estimate
rate). Medians over --repeats runs. Usage: python benchmarks/bop19_speed.py
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from evaluation import bop, bop19
from evaluation import errors as E
from evaluation.geometry.symmetry import symmetry_transforms
from evaluation.geometry.transforms import axis_angle_to_matrix
from evaluation.raster import CpuRenderer

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root
from benchmarks.gl_render import Renderer  # noqa: E402

LMO = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "lmo-dev"


def _rand_rot(rng: np.random.Generator, max_angle: float | None = None) -> np.ndarray:
    axis = rng.normal(size=3)
    ang = rng.uniform(-np.pi, np.pi) if max_angle is None else rng.uniform(-max_angle, max_angle)
    return axis_angle_to_matrix(axis, np.array([ang]))[0]


def build(root: Path, n_images: int, n_scenes: int, seed: int = 0) -> list[bop.Estimate]:
    """Write the dataset under root; return one perturbed-GT estimate per target."""
    rng = np.random.default_rng(seed)
    (root / "models").symlink_to(LMO / "models")
    cam = bop.read_camera_json(LMO / "camera.json")
    bop.write_camera_json(root / "camera.json", cam)
    infos = bop.read_models_info(LMO / "models" / "models_info.json")
    ids = sorted(infos)
    ren = Renderer(cam.width, cam.height)
    for i in ids:
        m = bop.load_model(bop.model_path(LMO / "models", i))
        ren.add_model(i, m.vertices, m.faces)
    targets, ests = [], []
    per_scene = n_images // n_scenes
    for s in range(1, n_scenes + 1):
        gt, cams, infos_s = {}, {}, {}
        sdir = bop.scene_dir(root, "test", s)
        for im in range(per_scene):
            poses = []
            cells = rng.permutation(12)[: len(ids)]  # a 4 x 3 grid across the view
            for i, c in zip(ids, cells):
                z = rng.uniform(800, 1100)
                x = ((c % 4) - 1.5) * 0.26 * z
                y = ((c // 4) - 1.0) * 0.26 * z
                poses.append(bop.GtPose(i, _rand_rot(rng), np.array([x, y, z])))
            depth, inst = ren.render_instances([(p.obj_id, p.R, p.t) for p in poses], cam.K)
            depth[depth == 0] = 1300.0
            depth[rng.uniform(size=depth.shape) < 0.02] = 0.0
            bop.write_depth(bop.image_path(sdir, "depth", im), depth)
            gi = []
            for k, p in enumerate(poses):
                full = int((ren.render_depth(p.obj_id, p.R, p.t, cam.K) > 0).sum())
                vis = int((inst == k).sum())
                gi.append(bop.GtInfo((0, 0, 0, 0), (0, 0, 0, 0), full, full, vis, vis / max(full, 1)))
                targets.append(bop.Target(s, im, p.obj_id, 1))
                R_e = _rand_rot(rng, np.deg2rad(4)) @ p.R
                ests.append(bop.Estimate(s, im, p.obj_id, float(rng.uniform()), R_e, p.t + rng.normal(0, 4, 3), 0.1))
            gt[im], cams[im], infos_s[im] = poses, bop.CameraInfo(cam.K, 1.0), gi
        bop.write_scene_gt(sdir / "scene_gt.json", gt)
        bop.write_scene_camera(sdir / "scene_camera.json", cams)
        bop.write_scene_gt_info(sdir / "scene_gt_info.json", infos_s)
    bop.write_targets(bop.targets_path(root, "test"), targets)
    ren.close()
    return ests


def baseline(root: Path, ests: list[bop.Estimate]) -> float:
    """Seconds for the per-pair loop over ``ests`` (two full renders per pair)."""
    cam = bop.read_camera_json(root / "camera.json")
    infos = bop.read_models_info(root / "models" / "models_info.json")
    ren = Renderer(cam.width, cam.height)
    pts, syms = {}, {}
    for i in infos:
        m = bop.load_model(bop.model_path(root / "models", i))
        ren.add_model(i, m.vertices, m.faces)
        pts[i], syms[i] = np.asarray(m.vertices), symmetry_transforms(infos[i])
    t0 = time.perf_counter()
    gts: dict[int, dict] = {}
    for e in ests:
        sdir = bop.scene_dir(root, "test", e.scene_id)
        if e.scene_id not in gts:
            gts[e.scene_id] = bop.read_scene_gt(sdir / "scene_gt.json")
        depth = bop.read_depth(bop.image_path(sdir, "depth", e.im_id))
        for g in gts[e.scene_id][e.im_id]:
            if g.obj_id != e.obj_id:
                continue
            d_e = ren.render_depth(e.obj_id, e.R, e.t, cam.K, roi=False)
            d_g = ren.render_depth(g.obj_id, g.R, g.t, cam.K, roi=False)
            E.vsd(depth, d_e, d_g, cam.K, 15.0, bop19.VSD_TAUS, diameter=infos[e.obj_id].diameter)
            E.mssd(e.R, e.t, g.R, g.t, pts[e.obj_id], *syms[e.obj_id], convex_hull=False)
            E.mspd(e.R, e.t, g.R, g.t, cam.K, pts[e.obj_id], *syms[e.obj_id])
    dt = time.perf_counter() - t0
    ren.close()
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline-estimates", type=int, default=160)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "lmolike"
        root.mkdir()
        t = time.perf_counter()
        ests = build(root, a.images, a.scenes)
        print(f"built {a.images} images, {len(ests)} estimates in {time.perf_counter() - t:.1f} s")
        render_time = [0.0]
        orig = CpuRenderer.render_depth_roi

        def timed(self, *args, **kw):
            t0 = time.perf_counter()
            out = orig(self, *args, **kw)
            render_time[0] += time.perf_counter() - t0
            return out

        fast1, fastn, rend, base = [], [], [], []
        bop19._PROCESS_STATE.clear()
        t = time.perf_counter()
        bop19.evaluate(root, ests[:8], metrics=["bop"], workers=1)  # loads models, renderer meshes, JIT cache
        cold = time.perf_counter() - t
        for _ in range(a.repeats):
            CpuRenderer.render_depth_roi = timed
            render_time[0] = 0.0
            t = time.perf_counter()
            s = bop19.evaluate(root, ests, metrics=["bop"], workers=1)
            fast1.append(time.perf_counter() - t)
            rend.append(render_time[0])
            CpuRenderer.render_depth_roi = orig
            t = time.perf_counter()
            bop19.evaluate(root, ests, metrics=["bop"], workers=a.workers)
            fastn.append(time.perf_counter() - t)
            sub = ests[:: max(1, len(ests) // a.baseline_estimates)][: a.baseline_estimates]
            base.append(baseline(root, sub) / len(sub))
        n = len(ests)
        f1, fn, r1, b = (statistics.median(x) for x in (fast1, fastn, rend, base))
        print(f"AR = {s.scores['bop19_average_recall']:.4f} (vsd {s.scores['bop19_average_recall_vsd']:.4f}, "
              f"mssd {s.scores['bop19_average_recall_mssd']:.4f}, mspd {s.scores['bop19_average_recall_mspd']:.4f})")
        print(f"medians of {a.repeats} runs, {n} estimates, 640x480 (models loaded beforehand in both, as the "
              f"baseline does; loading the 8 LM-O models, culling analysis and JIT cache once: {cold:.1f} s):")
        print(f"  fast, 1 process:        {f1:7.2f} s  {n / f1:7.1f} est/s  (rendering {r1:.2f} s, "
              f"the rest {f1 - r1:.2f} s)")
        print(f"  fast, {a.workers} processes:      {fn:7.2f} s  {n / fn:7.1f} est/s")
        print(f"  baseline per-pair loop: {b * n:7.2f} s  {1 / b:7.1f} est/s  (measured on "
              f"{min(a.baseline_estimates, n)} estimates)")
        print(f"  speed-up: {b * n / f1:.1f}x (1 process), {b * n / fn:.1f}x ({a.workers} processes)")


if __name__ == "__main__":
    main()
