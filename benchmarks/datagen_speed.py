"""Seconds per 640 x 480 image: raw Mitsuba path tracing (independent sampler, no denoiser;
benchmarks/datagen_quality.py measures the denoised defaults) at 16 and 64 spp, and the extra time
of all labels (scene depth, instance ids, masks, visible masks, gt_info, COCO RLE, three
primitive images per instance, and writing them) with 10 built-in objects in view.
Medians over --repeats images after one warm-up render. Usage:
python benchmarks/datagen_speed.py [--repeats 3] [--objects 10]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from datagen import pipeline
from datagen.config import load_config
from datagen.objects import sets
from datagen.writer import SceneWriter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--n-objects", type=int, default=10)
    a = ap.parse_args()
    base = {"objects.per_scene": (a.n_objects, a.n_objects), "objects.distractors": (0, 0),
            "camera.distance": (700.0, 800.0), "camera.elevation": (60.0, 75.0),
            "camera.look_at_jitter": 0.0, "images_per_scene": a.repeats + 1,
            "render.sampler": "independent", "render.denoise": False}
    s = sets.resolve("builtin")

    def scene(spp: int, max_depth: int, rr_depth: int) -> pipeline.Scene:
        """Scene 0 of seed 0 (the same scene at every setting) for these render settings."""
        cfg = load_config(None, **base, **{"render.spp": spp, "render.max_depth": max_depth,
                                           "render.rr_depth": rr_depth})
        job = pipeline.SceneJob("", "", 0, 0, cfg, str(s.models_dir), tuple(s.obj_ids),
                                flat_shading=True)
        return pipeline.setup_scene(job)

    times: dict[str, list[float]] = {"pbr16": [], "pbr64": [], "pbr64rr": [], "labels": []}
    n_view = []
    with tempfile.TemporaryDirectory() as tmp:
        writer = SceneWriter(Path(tmp), 0, 0.1, "jpg", {i: str(i) for i in s.obj_ids})
        settings = (("pbr16", 16, 6, 5), ("pbr64", 64, 6, 5), ("pbr64rr", 64, 4, 2))
        for name, spp, max_depth, rr_depth in settings:
            sc = scene(spp, max_depth, rr_depth)
            pipeline.render_rgb(sc, 0)  # warm-up: JIT compilation
            for k in range(1, sc.n_images):
                t0 = time.perf_counter()
                pipeline.render_rgb(sc, k)
                times[name].append(time.perf_counter() - t0)
        rgb = np.zeros((sc.height, sc.width, 3), np.uint8)
        for k, (R_w2c, t_w2c) in enumerate(sc.spec.cameras):
            t0 = time.perf_counter()
            poses, lab = pipeline.render_labels(sc, k)
            writer.add(k, rgb, lab, poses, sc.K, R_w2c, t_w2c, depth_exr=True)
            if k > 0:
                times["labels"].append(time.perf_counter() - t0)
                n_view.append(sum(g.px_count_visib > 0 for g in lab.gt_info))
    m = {k: statistics.median(v) for k, v in times.items()}
    print(f"640x480, {len(sc.spec.instances)} objects ({min(n_view)}-{max(n_view)} visible), "
          f"medians of {a.repeats}:")
    print(f"  PBR 16 spp:          {m['pbr16']:.3f} s")
    print(f"  PBR 64 spp:          {m['pbr64']:.3f} s  (max_depth 6, rr_depth 5, the default path length)")
    print(f"  PBR 64 spp, max_depth 4, rr_depth 2: {m['pbr64rr']:.3f} s")
    print(f"  all labels + writes: {m['labels']:.3f} s  "
          f"({100 * m['labels'] / m['pbr64']:.1f} % of PBR at 64 spp)")
    print(f"  whole image at 64 spp with labels: {m['pbr64'] + m['labels']:.3f} s")


if __name__ == "__main__":
    main()
