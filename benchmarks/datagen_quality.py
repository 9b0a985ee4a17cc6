"""Image quality per second of datagen's path tracer (Mitsuba 3: samplers, raw and denoised)
against Blender Cycles (what BlenderProc drives) on the same scenes.

    python benchmarks/datagen_quality.py [--scenes 2] [--repeats 3] [--ref-renders 4 --ref-spp 256]
        [--cycles-python .venv-cycles/bin/python] [--ref-dir out/datagen_quality/refs]
        [--out benchmarks/results/datagen_quality]
    python benchmarks/datagen_quality.py --report benchmarks/results/datagen_quality.json

Scenes: datagen's own (configs/datagen/default.yaml: a closed room with procedural
textures, area lights), 10 built-in parts, 640 x 480, one camera each. Per scene:

1. the converged reference of each renderer: the mean of --ref-renders independent renders
   (other seeds) of --ref-spp samples (Mitsuba: ldsampler; Cycles: raw, no denoiser), in
   linear RGB, cached in --ref-dir (a cached reference of another image size is refused in
   one line, exit 2). Its own noise floor is reported as the PSNR between the means of its
   two halves (the full reference is ~3 dB cleaner than that);
2. Mitsuba with each sampler (independent, multijitter, ldsampler, orthogonal)
   at the spp of SAMPLER_SPP (the samples actually taken are shown, since some round), the
   default config's light sampling (``render.env_sampling_weight``: in the closed room the
   environment is left to BSDF sampling) for every row and the reference. Each
   render is scored raw and, with the AOV pass of the same seed (datagen.denoise), denoised
   at each OIDN filter quality (high, balanced, fast), as ``render.denoise`` does;
3. Cycles (a separate venv with bpy, benchmarks/cycles_render.py; skipped with one line
   when it is missing) at 16/64 spp raw and at 4/16/64 with its OIDN denoiser (albedo +
   normal), no adaptive sampling, its default light clamping, the same path length;
   Mitsuba and Cycles alternate per scene, so both see the same machine load;
4. PSNR (dB) and SSIM (scikit-image) of the sRGB 8-bit images against the renderer's own
   reference (and the PSNR with the reference's own noise removed, :func:`noise_corrected`),
   and seconds per image: the median of --repeats renders of the built scene
   (Mitsuba ``mi.render`` after one untimed render that compiles its kernels, Cycles
   ``bpy.ops.render.render`` with persistent data after a warm-up render). Mitsuba's
   figure also has the labels (depth, masks, visible masks, gt_info, primitives; datagen's
   rasterizer), measured once per scene; Cycles' has none.

Prints a table per configuration (mean over scenes), each renderer's quality-per-second
frontier, and for each quality level on Cycles' frontier the time Mitsuba's frontier needs
for it (the ratio at equal PSNR), and the default config against raw independent 64 spp (the
old default); writes OUT.md and OUT.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from datagen import denoise, pipeline  # noqa: E402
from datagen.config import load_config  # noqa: E402
from datagen.objects.sets import resolve  # noqa: E402
from datagen.renderer import MitsubaRenderer, quad_mesh, room_quads, srgb8  # noqa: E402
from evaluation.bop.atomic import atomic_path, write_text  # noqa: E402


class BenchmarkError(Exception):
    """Bad input to the benchmark (a cached reference of another size): one line, exit 2."""

# spp asked of each sampler: multijitter takes squares, ldsampler powers of 4 (8 would take
# 16), orthogonal squares of primes (16 would take 25, 64 would take 121). stratified (squares)
# is left out to fit the run in 45 min: in the full-grid run (report of commit d9df134) it
# gave less PSNR than multijitter at every spp (0.5-1.6 dB denoised), its only frontier
# points (9 spp) between ldsampler 4's and multijitter 9's; that run also had ldsampler 256
# (48.4 dB denoised in 74 s).
SAMPLER_SPP = {"independent": (4, 8, 16, 32, 64), "ldsampler": (4, 16, 64), "multijitter": (4, 9, 16, 64),
               "orthogonal": (4, 9, 25, 49, 121)}
QUALITIES = ("high", "balanced", "fast")
CYCLES = (("cycles raw", 16, False), ("cycles raw", 64, False), ("cycles denoised", 4, True),
          ("cycles denoised", 16, True), ("cycles denoised", 64, True))


def scene_config(width: int, height: int):
    return load_config(REPO / "configs" / "datagen" / "default.yaml", **{
        "objects.per_scene": (10, 10), "images_per_scene": 1, "camera.width": width, "camera.height": height})


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    from skimage.metrics import structural_similarity

    return float(structural_similarity(a, b, channel_axis=2, data_range=255))


def export_scene(scene: pipeline.Scene, path: Path) -> None:
    """The scene as Cycles' input (benchmarks/cycles_render.py): world meshes, materials,
    textures, lights, camera."""
    spec, cfg = scene.spec, scene.job.cfg
    models = pipeline.load_models(scene.job.models_dir, scene.job.obj_ids)
    arrays, meshes = {}, []

    def add(v, f, material, uv=None):
        i = len(meshes)
        arrays[f"v{i}"], arrays[f"f{i}"] = np.asarray(v, np.float64), np.asarray(f, np.int64)
        if uv is not None:
            arrays[f"uv{i}"] = np.asarray(uv, np.float64)
        meshes.append(material)

    for inst in spec.instances:
        v, f, _, _ = models[inst.obj_id]
        m = inst.material
        add(v @ inst.R.T + inst.t, f, {"type": "principled", "base_color": list(map(float, m["base_color"])),
                                       "roughness": float(m["roughness"]), "specular": float(m["specular"]),
                                       "metallic": float(m["metallic"])})
    for d in spec.distractors:
        add(d.vertices, d.faces, {"type": "principled", "base_color": list(map(float, d.material["base_color"])),
                                  "roughness": float(d.material["roughness"])})
    room = cfg.room
    reps = room.floor_size / spec.texture_scale
    arrays["tex0"], arrays["tex1"] = spec.floor_texture, spec.wall_texture
    for name, tex, M in room_quads(room.floor_size, room.wall_height, room.walls):
        v, f = quad_mesh(M)
        uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * [reps, reps * tex]
        add(v, f, {"type": "textured", "texture": 0 if name == "floor" else 1, "roughness": 0.6}, uv)
    if spec.lights:  # one emitter of all panels, as datagen.renderer builds it
        radiance = np.mean([li.radiance for li in spec.lights], axis=0)
        for li in spec.lights:
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = np.diag([li.size / 2, -li.size / 2, -1.0]), li.centre
            v, f = quad_mesh(M)
            add(v, f, {"type": "emission", "radiance": list(map(float, radiance))})
    R, t = spec.cameras[0]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R.T, -R.T @ t
    meta = {"width": scene.width, "height": scene.height, "K": scene.K.tolist(), "T_world_cam": T.tolist(),
            "env_radiance": float(spec.env_radiance), "max_depth": cfg.render.max_depth, "meshes": meshes,
            "n_textures": 2}
    np.savez(path, meta=json.dumps(meta), **arrays)


def mitsuba_renderer(scene: pipeline.Scene, sampler: str, spp: int, r: MitsubaRenderer | None = None
                     ) -> MitsubaRenderer:
    """A renderer of ``scene`` with this sampler; ``r`` is rebuilt (its model files reused)."""
    cfg = scene.job.cfg
    if r is None:
        r = MitsubaRenderer(scene.width, scene.height, scene.K, spp, cfg.render.max_depth, cfg.render.variant,
                            scene.job.flat_shading, cfg.render.rr_depth, sampler,
                            env_sampling_weight=cfg.render.env_sampling_weight)
    r.sampler, r.spp = sampler, spp
    models = pipeline.load_models(scene.job.models_dir, scene.job.obj_ids)
    r.build(scene.spec, {i: models[i][:3] for i in scene.job.obj_ids}, cfg.room.floor_size,
            cfg.room.wall_height, cfg.room.walls)
    return r


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def load_reference(path: Path, size: tuple[int, int]) -> list[np.ndarray] | None:
    """The reference renders cached at ``path`` (an .npz of (n, H, W, 3) linear RGB), None when
    there is none. A cached file of another image size is refused in one line."""
    if not path.is_file():
        return None
    try:
        refs = np.load(path)["renders"]
    except (OSError, KeyError, ValueError) as e:
        raise BenchmarkError(f"{path}: not a reference of this benchmark ({e}); delete it") from None
    if refs.shape[1:3] != size[::-1]:
        raise BenchmarkError(f"{path}: renders: {refs.shape[2]} x {refs.shape[1]} px, this run renders "
                             f"{size[0]} x {size[1]}; delete it or choose another --ref-dir")
    return list(refs)


def save_reference(path: Path, refs: list[np.ndarray]) -> list[np.ndarray]:
    """Cache ``refs`` at ``path`` (atomically) and return them."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, renders=np.stack(refs))
    return refs


def noise_corrected(db: float, floor: float) -> float:
    """PSNR against the converged image estimated from the PSNR ``db`` against a reference that
    is the mean of n renders (n even) whose halves are ``floor`` dB apart: the reference's own
    noise (a quarter of the variance of the difference of its halves, for any n) is independent
    of the image's, so its MSE is subtracted. inf where nothing is left."""
    mse, mse_ref = 10 ** (-db / 10), 10 ** (-floor / 10) / 4
    return float(-10 * np.log10(mse - mse_ref)) if mse > mse_ref else float("inf")


def floor_db(refs: list[np.ndarray]) -> float:
    """A reference's own noise floor: PSNR between the means of its two halves."""
    h = len(refs) // 2
    return psnr(srgb8(np.mean(refs[:h], axis=0)), srgb8(np.mean(refs[h:], axis=0)))


def mitsuba_runs(scene: pipeline.Scene, s: int, repeats: int, ref_renders: int, ref_spp: int,
                 ref_dir: Path) -> tuple[dict, dict]:
    """Every (sampler, spp) is rendered ``repeats`` times; each render is scored raw and, with
    the AOV pass of the same seed, denoised at each filter quality, so a denoised time is
    raw + AOV pass + filter."""
    R, t = scene.spec.cameras[0]
    cache = ref_dir / f"mitsuba_scene{s}_{ref_renders}x{ref_spp}.npz"
    refs, r = load_reference(cache, (scene.width, scene.height)), None
    if refs is None:
        r = mitsuba_renderer(scene, "ldsampler", ref_spp)
        refs = save_reference(cache, [r.render_raw(R, t, 10_000 + k) for k in range(ref_renders)])
    ref = srgb8(np.mean(refs, axis=0))
    (_, labels_s) = min((timed(pipeline.render_labels, scene, 0) for _ in range(3)), key=lambda x: x[1])
    denoisers = {q: denoise.load(True, q) for q in QUALITIES}
    rows = {}
    for sampler, spps in SAMPLER_SPP.items():
        r = mitsuba_renderer(scene, sampler, spps[0], r)
        r.render_raw(R, t, 99)  # warm-up: Dr.Jit compiles a new configuration's kernels once
        r.render_aovs(R, t, 99)
        for spp in spps:
            r.spp = spp
            acc: dict[str, dict[str, list]] = {}
            for k in range(repeats):
                img, dt = timed(r.render_raw, R, t, k)
                taken = int(r._scene.sensors()[0].sampler().sample_count())  # before the AOV pass sets its own
                aux, dt_aux = timed(r.render_aovs, R, t, k)
                outs = {"raw": (img, dt)}
                for q, fn in denoisers.items():
                    den, dt_q = timed(fn, img, aux)
                    outs[f"denoised ({q})"] = (den, dt + dt_aux + dt_q)
                for name, (im, sec) in outs.items():
                    a = acc.setdefault(name, {"psnr": [], "ssim": [], "s": []})
                    a["psnr"].append(psnr(srgb8(im), ref))
                    a["ssim"].append(ssim(srgb8(im), ref))
                    a["s"].append(sec)
            for name, a in acc.items():
                rows[(f"mitsuba {name} {sampler}", spp)] = {
                    "renderer": "mitsuba", "spp": taken, "psnr": float(np.mean(a["psnr"])),
                    "ssim": float(np.mean(a["ssim"])), "render_s": statistics.median(a["s"]), "labels_s": labels_s}
            print(f"  mitsuba {sampler} {spp} spp ({taken} taken): raw {rows[(f'mitsuba raw {sampler}', spp)]['psnr']:.1f} dB "
                  f"{rows[(f'mitsuba raw {sampler}', spp)]['render_s']:.2f} s", flush=True)
    return rows, {"floor_db": floor_db(refs), "ref": f"{ref_renders} x {ref_spp} spp ldsampler"}


def cycles_runs(scene: pipeline.Scene, s: int, python: Path, repeats: int, ref_renders: int, ref_spp: int,
                ref_dir: Path) -> tuple[dict, dict]:
    cache = ref_dir / f"cycles_scene{s}_{ref_renders}x{ref_spp}.npz"
    cached = load_reference(cache, (scene.width, scene.height))
    with tempfile.TemporaryDirectory(prefix="cycles-") as tmp:
        tmp = Path(tmp)
        export_scene(scene, tmp / "scene.npz")
        jobs = [] if cached else [{"name": f"ref{k}", "spp": ref_spp, "denoise": False, "seed": 10_000 + k}
                                  for k in range(ref_renders)]
        for name, spp, den in CYCLES:
            jobs += [{"name": f"{name.replace(' ', '_')}_{spp}_{k}", "spp": spp, "denoise": den, "seed": k}
                     for k in range(repeats)]
        (tmp / "jobs.json").write_text(json.dumps(jobs))
        r = subprocess.run([str(python), str(REPO / "benchmarks" / "cycles_render.py"), str(tmp / "scene.npz"),
                            str(tmp / "jobs.json"), str(tmp / "out")], capture_output=True, text=True, check=False)
        if r.returncode != 0:
            raise RuntimeError(f"cycles_render.py failed:\n{r.stderr[-3000:]}")
        times = json.loads((tmp / "out" / "times.json").read_text())
        refs = cached or save_reference(cache, [np.load(tmp / "out" / f"ref{k}.npy") for k in range(ref_renders)])
        ref = srgb8(np.mean(refs, axis=0))
        rows = {}
        for name, spp, _ in CYCLES:
            keys = [f"{name.replace(' ', '_')}_{spp}_{k}" for k in range(repeats)]
            imgs = [srgb8(np.load(tmp / "out" / f"{k}.npy")) for k in keys]
            rows[(name, spp)] = {"renderer": "cycles", "spp": spp, "psnr": float(np.mean([psnr(i, ref) for i in imgs])),
                                 "ssim": float(np.mean([ssim(i, ref) for i in imgs])),
                                 "render_s": statistics.median(times[k] for k in keys), "labels_s": 0.0}
        return rows, {"floor_db": floor_db(refs), "ref": f"{ref_renders} x {ref_spp} spp raw"}


def frontier(points: list[tuple[float, float, str]]) -> list[tuple[float, float, str]]:
    """(seconds, PSNR, label) points that no faster point beats in PSNR, fastest first."""
    out: list[tuple[float, float, str]] = []
    for p in sorted(points):
        if not out or p[1] > out[-1][1]:
            out.append(p)
    return out


def time_for(front: list[tuple[float, float, str]], db: float) -> float | None:
    """Seconds a frontier needs to reach ``db`` (log-linear between its points), None if never."""
    if not front or front[-1][1] < db:
        return None
    if front[0][1] >= db:
        return front[0][0]
    for (t0, q0, _), (t1, q1, _) in itertools.pairwise(front):
        if q1 >= db:
            return float(np.exp(np.log(t0) + (db - q0) / (q1 - q0) * (np.log(t1) - np.log(t0))))
    return None


def default_row(mean: dict) -> tuple[str, dict] | None:
    """The grid row that configs/datagen/default.yaml's render settings produce, if measured."""
    rc = scene_config(64, 48).render
    name = f"mitsuba {f'denoised ({rc.denoise_quality})' if rc.denoise else 'raw'} {rc.sampler}"
    return (f"{name} {rc.spp}", mean[(name, rc.spp)]) if (name, rc.spp) in mean else None


def report(run: dict) -> str:
    """The markdown report of a run (the JSON this benchmark writes)."""
    per_scene = [{(r["name"], r["spp_asked"]): r for r in rows} for rows in run["scenes"]]
    refs, info = run["references"], run["run"]
    for rows, ref in zip(per_scene, refs, strict=True):
        for r in rows.values():
            r["psnr_true"] = noise_corrected(r["psnr"], ref[r["renderer"]]["floor_db"])
    keys = list(per_scene[0])
    mean = {k: {f: (float(np.mean([r[k][f] for r in per_scene])) if f not in ("renderer", "name") else per_scene[0][k][f])
                for f in per_scene[0][k]} for k in keys}
    lines = ["# Datagen quality per second (benchmarks/datagen_quality.py)", "",
             f"{len(per_scene)} scenes (configs/datagen/default.yaml, 10 built-in parts, closed room), "
             f"{info['width']} x {info['height']}, {info['cpus']} CPU cores; means over scenes, seconds the median of "
             f"{info['repeats']} renders. Each renderer against its own reference; reference noise floors (PSNR "
             "between its halves; the whole reference is ~3 dB cleaner): " + "; ".join(
                 f"scene {i}: Mitsuba {r['mitsuba']['floor_db']:.1f} dB ({r['mitsuba']['ref']})"
                 + (f", Cycles {r['cycles']['floor_db']:.1f} dB ({r['cycles']['ref']})" if r["cycles"] else "")
                 for i, r in enumerate(refs)) + ". Mitsuba's denoised seconds are the raw render, the "
             f"AOV pass ({denoise.AUX_SPP} spp) and the filter; its 'with labels' adds datagen's rasterized labels "
             "(depth, masks, visible masks, gt_info, primitives).", "",
             "'PSNR dB, reference noise removed' estimates the PSNR against the converged image: the MSE less the "
             "reference's own (a quarter of the MSE between its halves); the frontiers and bars use the measured PSNR.",
             "", "| configuration | spp (taken) | PSNR dB | PSNR dB, reference noise removed | SSIM | s render | "
             "s with labels |", "|---|---|---|---|---|---|---|"]
    for (name, spp), m in mean.items():
        lines.append(f"| {name} | {spp} ({m['spp']:.0f}) | {m['psnr']:.2f} | {m['psnr_true']:.2f} | {m['ssim']:.3f} | "
                     f"{m['render_s']:.2f} | {m['render_s'] + m['labels_s']:.2f} |")
    fronts = {}
    for ren in ("mitsuba", "cycles"):
        pts = [(m["render_s"] + m["labels_s"], m["psnr"], f"{n} {spp}") for (n, spp), m in mean.items()
               if m["renderer"] == ren]
        if pts:
            fronts[ren] = frontier(pts)
            lines += ["", f"Frontier of {ren} (s per image{' with labels' if ren == 'mitsuba' else ''}, PSNR): "
                      + ", ".join(f"{lab} {t:.2f} s {q:.1f} dB" for t, q, lab in fronts[ren])]
    if "cycles" in fronts:
        lines += ["", "| Cycles point | Cycles s | Mitsuba s for the same PSNR | ratio |", "|---|---|---|---|"]
        for t, q, lab in fronts["cycles"]:
            tm = time_for(fronts["mitsuba"], q)
            lines.append(f"| {lab} ({q:.1f} dB) | {t:.2f} | {'-' if tm is None else f'{tm:.2f}'} | "
                         f"{'not reached' if tm is None else f'{t / tm:.2f}x'} |")
        true = {ren: frontier([(m["render_s"] + m["labels_s"], m["psnr_true"], f"{n} {spp}")
                               for (n, spp), m in mean.items() if m["renderer"] == ren]) for ren in fronts}
        lines += ["", "The same with each reference's noise removed:", "",
                  "| Cycles point | Cycles s | Mitsuba s for the same PSNR | ratio |", "|---|---|---|---|"]
        for t, q, lab in true["cycles"]:
            tm = time_for(true["mitsuba"], q)
            lines.append(f"| {lab} ({q:.1f} dB) | {t:.2f} | {'-' if tm is None else f'{tm:.2f}'} | "
                         f"{'not reached' if tm is None else f'{t / tm:.2f}x'} |")
    base, d = mean.get(("mitsuba raw independent", 64)), default_row(mean)
    if base and d:
        tb, td = base["render_s"] + base["labels_s"], d[1]["render_s"] + d[1]["labels_s"]
        lines += ["", f"Default config (configs/datagen/default.yaml, {d[0]}): {d[1]['psnr']:.2f} dB in {td:.2f} s "
                  f"with labels, against raw independent 64 spp (the old default's sampler and spp, with today's light sampling): {base['psnr']:.2f} dB in "
                  f"{tb:.2f} s; {d[1]['psnr'] - base['psnr']:+.2f} dB in {td / tb:.2f} of its time."]
        ok = d[1]["psnr"] >= base["psnr"] and td <= tb / 3
        lines += ["", "## The bars of issue #14", "",
                  f"- {'PASS' if ok else 'FAIL'}: the default config reaches raw 64 spp's PSNR in at most a third "
                  f"of its time with labels (goal: +10 dB at about 3 s)"]
        if "cycles" in fronts:
            ahead = [(lab, time_for(fronts["mitsuba"], q), t) for t, q, lab in fronts["cycles"]]
            ok = all(tm is not None and tm < t for _, tm, t in ahead)
            lines.append(f"- {'PASS' if ok else 'FAIL'}: at every quality level of Cycles' frontier, Mitsuba's "
                         "frontier is faster (" + "; ".join(
                             f"{lab}: {'not reached' if tm is None else f'{t / tm:.2f}x'}" for lab, tm, t in ahead) + ")")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ref-renders", type=int, default=4)
    ap.add_argument("--ref-spp", type=int, default=256, help="a power of 4 (ldsampler rounds up to one)")
    ap.add_argument("--cycles-ref-renders", type=int, default=4)
    ap.add_argument("--cycles-ref-spp", type=int, default=128)
    ap.add_argument("--ref-dir", type=Path, default=REPO / "out" / "datagen_quality" / "refs",
                    help="cache of the references, reused by a later run of the same scenes and size")
    ap.add_argument("--cycles-python", type=Path, default=REPO / ".venv-cycles" / "bin" / "python")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "datagen_quality")
    ap.add_argument("--report", type=Path, help="only rewrite OUT.md from this run's JSON")
    a = ap.parse_args()
    if a.report:
        text = report(json.loads(a.report.read_text()))
        print(text)
        write_text(a.out.with_suffix(".md"), text)
        return
    if a.ref_renders < 2 or a.cycles_ref_renders < 2:
        ap.error("--ref-renders and --cycles-ref-renders must be >= 2 (the halves give a reference's noise floor)")
    cycles = a.cycles_python.is_file()
    if not cycles:
        print(f"{a.cycles_python} not found: the Cycles rows are skipped (install: python3.11 -m venv .venv-cycles "
              f"&& .venv-cycles/bin/pip install bpy==5.0.1)")
    cfg = scene_config(a.width, a.height)
    obj_set = resolve("builtin")
    per_scene, refs = [], []
    try:
        for s in range(a.scenes):
            job = pipeline.SceneJob(str(REPO / "out" / "datagen_quality"), "test", s, 100, cfg,
                                    str(obj_set.models_dir), tuple(obj_set.obj_ids), flat_shading=True,
                                    threads=os.cpu_count() or 1)
            scene = pipeline.setup_scene(job)
            rows, ref_m = mitsuba_runs(scene, s, a.repeats, a.ref_renders, a.ref_spp, a.ref_dir)
            ref_c = None
            if cycles:
                rc, ref_c = cycles_runs(scene, s, a.cycles_python, a.repeats, a.cycles_ref_renders,
                                        a.cycles_ref_spp, a.ref_dir)
                rows |= rc
            per_scene.append([{"name": n, "spp_asked": spp, **v} for (n, spp), v in rows.items()])
            refs.append({"mitsuba": ref_m, "cycles": ref_c})
            print(f"scene {s}: Mitsuba reference floor {ref_m['floor_db']:.1f} dB"
                  + (f", Cycles {ref_c['floor_db']:.1f} dB" if ref_c else ""), flush=True)
    except BenchmarkError as e:
        print(f"datagen_quality: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    run = {"run": {"width": a.width, "height": a.height, "repeats": a.repeats, "cpus": os.cpu_count()},
           "scenes": per_scene, "references": refs}
    write_text(a.out.with_suffix(".json"), json.dumps(run, indent=1) + "\n")
    text = report(run)
    print(text)
    write_text(a.out.with_suffix(".md"), text)
    print(f"wrote {a.out.with_suffix('.md')} and {a.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
