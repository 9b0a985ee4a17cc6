"""Depth rendering speed: the OpenGL ``Renderer`` vs the numba ``CpuRenderer``.

1. Every LM-O model at its ground-truth pose in image 3 of test scene 000002, 640x480:
   ``render_depth_roi`` (the crop that evaluation uses) with ``Renderer`` (GL, llvmpipe
   here) and ``CpuRenderer`` (numba), and the GL full-frame ``render_depth(roi=False)``
   (what a per-pair evaluation loop renders): median times per model, GL / CPU ratios,
   whether the CPU backend culls back faces, and whether the two masks agree. The CPU
   time is given twice: interleaved with the GL calls (which evict its mesh from the
   caches, as other work between renders does) and in rounds of its own (warm caches).
2. The same at random poses (a spread of distances and orientations), as the sum over
   models of the per-model medians.
3. The first-call cost of the CPU kernel in a fresh process (numba compile or load from
   its on-disk cache) and of ``add_model``.

All paths run in the same process, interleaved in rounds (one call of each path per
round) so that load from other processes hits them alike; medians over the rounds.

    python benchmarks/render_speed.py [--rounds 40] [--lmo PATH] [--no-first-call]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from evaluation import bop
from evaluation.raster import CpuRenderer

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root
from benchmarks.gl_render import Renderer  # noqa: E402  (sets PYOPENGL_PLATFORM=egl unless set)

LMO_DEV = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "lmo-dev"


def interleaved_ms(calls: list, rounds: int, warmup: int = 2) -> np.ndarray:
    """Median wall time (ms) of each of ``calls``, timed in ``rounds`` rounds of one call
    each (after ``warmup`` rounds)."""
    for _ in range(warmup):
        for c in calls:
            c()
    t = np.zeros((rounds, len(calls)))
    for i in range(rounds):
        for j, c in enumerate(calls):
            t0 = time.perf_counter()
            c()
            t[i, j] = time.perf_counter() - t0
    return 1e3 * np.median(t, axis=0)


def random_poses(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random rotations, translations in front of the LM-O camera at 0.4-1.5 m."""
    out = []
    for _ in range(n):
        q = rng.normal(size=4)
        w, x, y, z = q / np.linalg.norm(q)
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        out.append((R, np.array([*rng.uniform(-150, 150, 2), rng.uniform(400, 1500)])))
    return out


FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from evaluation import bop
from evaluation.raster import CpuRenderer
t1 = time.perf_counter()
m = bop.load_model(bop.model_path({models!r}, 1))
r = CpuRenderer(640, 480)
t2 = time.perf_counter()
r.add_model(1, m.vertices, m.faces)
t3 = time.perf_counter()
K = np.array([[572.0, 0, 320], [0, 573, 240], [0, 0, 1]])
r.render_depth(1, np.eye(3), np.array([0.0, 0, 500]), K)
t4 = time.perf_counter()
print(f"{{t1 - t0:.2f}} {{t3 - t2:.2f}} {{t4 - t3:.2f}}")
"""


def first_call(lmo: Path) -> None:
    """Import, add_model and first render of a fresh process (the kernel's cache is
    already written by this process, so this is the cached case)."""
    code = FIRST_CALL.format(models=str(lmo / "models"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    t_import, t_add, t_first = (float(x) for x in out.stdout.split())
    print(f"\nfresh process: import {t_import:.2f} s, add_model (obj 1) {t_add:.2f} s, first "
          f"render {t_first:.2f} s (kernel loaded from numba's on-disk cache; compiling it "
          f"without a cache takes several seconds, once)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=40, help="interleaved rounds per model")
    ap.add_argument("--poses", type=int, default=5, help="random poses per model (part 2)")
    ap.add_argument("--lmo", type=Path, default=LMO_DEV, help="the lmo-dev dataset folder")
    ap.add_argument("--no-first-call", action="store_true", help="skip part 3")
    args = ap.parse_args()
    scene = args.lmo / "test" / "000002"
    gts = bop.read_scene_gt(scene / "scene_gt.json")[3]
    K = bop.read_scene_camera(scene / "scene_camera.json")[3].K
    gl, cpu = Renderer(640, 480), CpuRenderer(640, 480)
    meshes = {}
    for gt in gts:
        meshes[gt.obj_id] = bop.load_model(bop.model_path(args.lmo / "models", gt.obj_id))
        for r in (gl, cpu):
            r.add_model(gt.obj_id, meshes[gt.obj_id].vertices, meshes[gt.obj_id].faces)

    print("1. LM-O test scene 000002, image 3, GT poses, 640x480; median ms of "
          f"{args.rounds} interleaved rounds")
    print(" obj  faces  crop px  obj px | GL full  GL ROI  CPU ROI | full/CPU  ROI/CPU | CPU alone"
          "  culled  masks differ")
    totals = np.zeros(4)
    for gt in gts:
        o, R, t = gt.obj_id, gt.R, gt.t
        calls = [lambda o=o, R=R, t=t: gl.render_depth(o, R, t, K, roi=False),
                 lambda o=o, R=R, t=t: gl.render_depth_roi(o, R, t, K),
                 lambda o=o, R=R, t=t: cpu.render_depth_roi(o, R, t, K)]
        (d_gl, _), (d_cpu, _) = calls[1](), calls[2]()
        ms = np.append(interleaved_ms(calls, args.rounds), interleaved_ms(calls[2:], args.rounds))
        totals += ms
        culled = cpu._meshes[o].cull is not None
        differ = ((d_gl > 0) != (d_cpu > 0)).sum()
        print(f"{o:4d} {len(meshes[o].faces):6d} {d_cpu.size:8d} {(d_cpu > 0).sum():7d} |"
              f" {ms[0]:7.2f} {ms[1]:7.2f} {ms[2]:8.3f} |"
              f" {ms[0] / ms[2]:7.1f}x {ms[1] / ms[2]:7.1f}x |"
              f" {ms[3]:9.3f}  {'yes' if culled else 'no ':3s}   {differ:4d} px")
    print(f" all {len(gts)}, sum of medians: GL full {totals[0]:.2f} ms, GL ROI {totals[1]:.2f} ms,"
          f" CPU ROI {totals[2]:.2f} ms (alone {totals[3]:.2f} ms); ratios"
          f" {totals[0] / totals[2]:.1f}x (full/CPU), {totals[1] / totals[2]:.1f}x (ROI/CPU),"
          f" {totals[0] / totals[3]:.1f}x and {totals[1] / totals[3]:.1f}x (alone)")

    print(f"\n2. {args.poses} random poses per model (0.4-1.5 m), render_depth_roi, sum over "
          "models and poses of the medians")
    rng = np.random.default_rng(0)
    totals = np.zeros(2)
    for gt in gts:
        for R, t in random_poses(rng, args.poses):
            calls = [lambda o=gt.obj_id, R=R, t=t, r=r: r.render_depth_roi(o, R, t, K)
                     for r in (gl, cpu)]
            totals += interleaved_ms(calls, max(3, args.rounds // 4), warmup=1)
    n = len(gts) * args.poses
    print(f" per render: GL {totals[0] / n:.2f} ms, CPU {totals[1] / n:.3f} ms, "
          f"ratio {totals[0] / totals[1]:.1f}x")
    gl.close()
    if not args.no_first_call:
        first_call(args.lmo)


if __name__ == "__main__":
    main()
