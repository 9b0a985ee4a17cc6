"""Runtime of the automatic symmetry annotation (``evaluate symmetries``) per model.

    python benchmarks/symmetry_speed.py [--repeats 3] [--sets builtin,lmo]
                                        [--out benchmarks/results/symmetry_speed.json]

Per model of the built-in parts (CAD, ``--tol 0.5``) and of the real LM-O scans in
../shared/datasets/lmo-dev (``--scan``), the mesh loaded beforehand, after one warm-up
call that loads numba's cached kernels:

1. ``find_symmetries``: the median of ``--repeats`` runs (seconds), and what it found;
2. its exact residual (vertices and surface samples moved by one transform, distance to
   the surface) with the numba kernel of ``evaluation.symmetries.MeshDistance`` against the
   plain baseline ``trimesh.proximity.closest_point`` on the same points, in the same
   process: medians and their ratio.

Writes the JSON and a Markdown table beside it (``.md``). Run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import trimesh

from evaluation import bop
from evaluation import symmetries as sym
from evaluation.bop.atomic import write_text

REPO = Path(__file__).resolve().parents[1]
LMO = REPO.parent / "shared" / "datasets" / "lmo-dev" / "models"


def _models(names: list[str]) -> list[tuple[str, int, Path, dict]]:
    out = []
    if "builtin" in names:
        from datagen.objects import sets

        s = sets.resolve("builtin")
        out += [("builtin", i, s.model_path(i), {}) for i in s.obj_ids]
    if "lmo" in names:
        infos = bop.read_models_info(LMO / "models_info.json")
        out += [("lmo", i, bop.model_path(LMO, i), {"scan_tol": sym.SCAN_TOL}) for i in sorted(infos)]
    return out


def _median_time(fn, repeats: int) -> tuple[float, list[float], object]:
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sets", default="builtin,lmo")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "symmetry_speed.json")
    a = ap.parse_args()
    models = _models(a.sets.split(","))
    warm = bop.load_model(models[0][2])
    sym.find_symmetries(warm, **models[0][3])  # numba's kernels from its disk cache (or compiled)
    rows = []
    print(f"{'set':>7} {'obj':>4} {'verts':>6} {'faces':>6} {'found':>22} {'median s':>9} "
          f"{'exact res. ms':>13} {'trimesh ms':>10} {'ratio':>6}")
    for set_name, obj_id, path, kw in models:
        mesh = bop.load_model(path)
        med, times, res = _median_time(lambda m=mesh, k=kw: sym.find_symmetries(m, **k), a.repeats)
        samples, _ = trimesh.sample.sample_surface(mesh, 2000, seed=3)
        pts = np.concatenate([mesh.vertices[:6000], samples])
        R = trimesh.transformations.rotation_matrix(0.37, [0, 0, 1])[:3, :3]
        moved = pts @ R.T
        md = sym.MeshDistance(mesh.vertices, mesh.faces)
        fast, fast_t, d_fast = _median_time(lambda md=md, p=moved: md(p), a.repeats)
        base, base_t, d_base = _median_time(lambda m=mesh, p=moved: trimesh.proximity.closest_point(m, p)[1],
                                            a.repeats)
        found = f"{len(res.discrete)} disc + {len(res.continuous)} cont"
        rows.append({"set": set_name, "obj_id": obj_id, "vertices": len(mesh.vertices), "faces": len(mesh.faces),
                     "mode": "scan" if kw else "cad", "tolerance_mm": res.tolerance_mm, "quantile": res.quantile,
                     "discrete": len(res.discrete), "continuous": len(res.continuous),
                     "inertia_case": res.inertia_case, "seconds": times, "median_s": med,
                     "residual_points": len(pts), "exact_residual_s": fast_t, "trimesh_residual_s": base_t,
                     "exact_vs_trimesh_max_diff_mm": float(np.abs(np.asarray(d_fast) - np.asarray(d_base)).max()),
                     "speedup_of_medians": base / fast})
        print(f"{set_name:>7} {obj_id:>4} {len(mesh.vertices):>6} {len(mesh.faces):>6} {found:>22} {med:>9.2f} "
              f"{fast * 1e3:>13.1f} {base * 1e3:>10.1f} {base / fast:>6.1f}")
    meta = {"cpus": os.cpu_count(), "machine": platform.processor() or platform.machine(), "repeats": a.repeats,
            "load_average_1min": os.getloadavg()[0]}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(a.out, json.dumps({**meta, "rows": rows}, indent=1) + "\n")
    write_text(a.out.with_suffix(".md"), _markdown(rows, meta))
    print(f"wrote {a.out} and {a.out.with_suffix('.md')}")


def _markdown(rows: list[dict], meta: dict) -> str:
    scale = (f"**Scale:** {len(rows)} models, median of {meta['repeats']} runs each, {meta['cpus']} CPUs "
             f"(1-min load average {meta['load_average_1min']:.1f} when it finished); the mesh loaded "
             "beforehand. Built-in parts: CAD tolerance (max. distance <= 0.5 mm); LM-O scans: `--scan` "
             f"(q{sym.SCAN_QUANTILE * 100:g} <= {sym.SCAN_TOL:g} x diameter).")
    exact = ("Exact residual: distances of the moved vertices (at most 6000) and 2000 surface samples to "
             "the surface, numba kernel vs `trimesh.proximity.closest_point` on the same points.")
    header = ("| set | obj | vertices | faces | mode | inertia | found | median s | exact residual ms "
              "| trimesh ms | speed-up |")
    lines = ["# Symmetry annotation speed (benchmarks/symmetry_speed.py)", "", scale, "", exact, "", header,
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        found = f"{r['discrete']} discrete, {r['continuous']} continuous"
        lines.append(f"| {r['set']} | {r['obj_id']} | {r['vertices']} | {r['faces']} | {r['mode']} | "
                     f"{r['inertia_case']} | {found} | {r['median_s']:.2f} | "
                     f"{statistics.median(r['exact_residual_s']) * 1e3:.1f} | "
                     f"{statistics.median(r['trimesh_residual_s']) * 1e3:.1f} | {r['speedup_of_medians']:.1f}x |")
    lines.append("")
    for s in sorted({r["set"] for r in rows}):
        t = [r["median_s"] for r in rows if r["set"] == s]
        lines.append(f"- {s}: {sum(t):.1f} s for {len(t)} models (median {statistics.median(t):.2f} s, "
                     f"max {max(t):.2f} s per model)")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
