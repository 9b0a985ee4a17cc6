"""``datagen render``: scenes in, BOP dataset out. One scene is one job; jobs run in
this process, on a Dask LocalCluster bound to 127.0.0.1, or on a given scheduler.

Determinism: a scene depends only on (global seed, scene id): its sampler Generator is
seeded with [seed, scene_id] and each image's path-tracing seed with a hash of
(seed, scene_id, im_id), so the output does not depend on the number of workers.
Resilience: each scene is written to a temporary folder and renamed when complete;
--resume skips complete scenes and redoes unfinished ones.
"""

from __future__ import annotations

import os
import shutil
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evaluation import bop
from prima6d_common.tmpfiles import clean_stale, tmp_name

from .config import DatagenConfig

_STATE: dict[str, object] = {}


@dataclass(frozen=True)
class SceneJob:
    """One scene to render (picklable, sent to workers)."""

    out: str
    split: str
    scene_id: int
    seed: int
    cfg: DatagenConfig
    models_dir: str
    obj_ids: tuple[int, ...]
    flat_shading: bool
    threads: int = 0
    scan: bool = False  # a robot scan sequence (datagen scan) instead of random cameras


def camera_matrix(cfg: DatagenConfig) -> tuple[int, int, np.ndarray]:
    """(width, height, K): intrinsics from ``bop_camera`` (a BOP camera.json) or from
    fx/cx/cy at 640 x 480, scaled to ``width`` x ``height`` when those are given.
    fy := fx, since Mitsuba's pinhole camera has square pixels."""
    cc = cfg.camera
    if cc.bop_camera is not None:
        cam = bop.read_camera_json(cc.bop_camera)
        w0, h0, fx, cx, cy = cam.width, cam.height, cam.K[0, 0], cam.K[0, 2], cam.K[1, 2]
    else:
        w0, h0, fx = 640, 480, cc.fx
        cx = cc.cx if cc.cx is not None else w0 / 2
        cy = cc.cy if cc.cy is not None else h0 / 2
    w, h = cc.width or w0, cc.height or h0
    sx, sy = w / w0, h / h0
    K = np.array([[fx * sx, 0.0, cx * sx], [0.0, fx * sx, cy * sy], [0.0, 0.0, 1.0]])
    return int(w), int(h), K


def image_seed(seed: int, scene_id: int, im_id: int) -> int:
    """Path-tracing seed of one image."""
    return zlib.crc32(f"{seed}/{scene_id}/{im_id}".encode()) & 0x7FFFFFFF


def _models(models_dir: str, obj_ids: tuple[int, ...]) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray | None, float]]:
    key = f"models:{models_dir}"
    cache = _STATE.setdefault(key, {})
    infos = bop.read_models_info(Path(models_dir) / "models_info.json")
    for i in obj_ids:
        if i not in cache:
            m = bop.load_model(bop.model_path(models_dir, i))
            col = None
            vc = getattr(m.visual, "vertex_colors", None)
            if m.visual.kind == "vertex" and vc is not None and len(vc) == len(m.vertices):
                col = (np.asarray(vc)[:, :3].astype(np.float32) / 255.0) ** 2.2  # sRGB -> linear albedo
            cache[i] = (np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), col, infos[i].diameter)
    return cache  # type: ignore[return-value]


def render_scene(job: SceneJob, on_image: Callable[[], None] | None = None) -> int:
    """Render and write one scene; returns its number of images."""
    from .labels import Labeler
    from .noise import noisy_depth
    from .renderer import MitsubaRenderer, quad_mesh, room_quads, set_threads
    from .sampler import sample_scene
    from .writer import SceneWriter

    cfg = job.cfg
    w, h, K = camera_matrix(cfg)
    if job.threads:
        set_threads(job.threads)
    models = _models(job.models_dir, job.obj_ids)
    rc = cfg.render
    key = f"render:{w}x{h}:{rc.spp}:{rc.max_depth}:{rc.rr_depth}:{job.flat_shading}:{K.tobytes().hex()}"
    if key not in _STATE:
        _STATE[key] = (MitsubaRenderer(w, h, K, rc.spp, rc.max_depth, rc.variant, job.flat_shading, rc.rr_depth),
                       Labeler(w, h))
    pbr, labeler = _STATE[key]
    rng = np.random.default_rng([job.seed, job.scene_id])
    spec = sample_scene(rng, cfg, {i: models[i][:2] for i in job.obj_ids}, list(job.obj_ids), cfg.images_per_scene)
    robot = None
    if job.scan:
        from .scan import plan_scan, robot_scene

        spec = shift_scene(spec, np.array([*cfg.scan.table_centre, 0.0]))
        target = np.mean([inst.t for inst in spec.instances], axis=0)
        scan = plan_scan(np.random.default_rng([job.seed, job.scene_id, 2]), cfg.scan, target, cfg.images_per_scene)
        spec.cameras = scan.cameras
        robot = robot_scene(scan)
    pbr.build(spec, {i: models[i][:3] for i in job.obj_ids}, cfg.room.floor_size, cfg.room.wall_height,
              cfg.room.walls)
    for inst in spec.instances:
        v, f, _, diam = models[inst.obj_id]
        labeler.add_model(inst.obj_id, v, f, diam)
    surfaces = [(d.vertices, d.faces) for d in spec.distractors]
    surfaces += [quad_mesh(M) for _, _, M in room_quads(cfg.room.floor_size, cfg.room.wall_height, cfg.room.walls)]
    n_surf = labeler.set_surfaces(surfaces)
    split_dir = Path(job.out) / job.split
    names = {i: f"obj_{i:06d}" for i in job.obj_ids}
    writer = SceneWriter(split_dir, job.scene_id, cfg.labels.depth_scale, cfg.labels.rgb_format, names)
    noise_rng = np.random.default_rng([job.seed, job.scene_id, 1])
    for im_id, (R_w2c, t_w2c) in enumerate(spec.cameras):
        poses = [bop.GtPose(inst.obj_id, R_w2c @ inst.R, R_w2c @ inst.t + t_w2c) for inst in spec.instances]
        labels = labeler.label([(p.obj_id, p.R, p.t) for p in poses], n_surf, R_w2c, t_w2c, K,
                               primitives=cfg.labels.primitives)
        rgb = pbr.render(R_w2c, t_w2c, image_seed(job.seed, job.scene_id, im_id))
        noisy = noisy_depth(labels.depth, cfg.labels.noise, noise_rng) if cfg.labels.noise.enabled else None
        writer.add(im_id, rgb, labels, poses, K, R_w2c, t_w2c, cfg.labels.depth_exr, noisy)
        if on_image:
            on_image()
    if robot is not None:
        bop.write_scene_robot(writer.dir / "scene_robot.json", robot)
    writer.finish()
    return len(spec.cameras)


def shift_scene(spec, offset: np.ndarray):
    """The scene moved by ``offset`` (mm): objects, distractors and lights (the room
    stays centred on the world origin)."""
    import dataclasses

    return dataclasses.replace(
        spec,
        instances=[dataclasses.replace(i, t=i.t + offset) for i in spec.instances],
        distractors=[dataclasses.replace(d, vertices=d.vertices + offset) for d in spec.distractors],
        lights=[dataclasses.replace(li, centre=li.centre + offset) for li in spec.lights])


def complete_scenes(split_dir: Path) -> set[int]:
    """Scene ids whose folder has been renamed to its final name."""
    if not split_dir.is_dir():
        return set()
    return {int(p.name) for p in split_dir.iterdir() if p.is_dir() and p.name.isdigit() and len(p.name) == 6}


def write_dataset_files(out: Path, models_dir: Path, models_eval_dir: Path | None, cfg: DatagenConfig) -> None:
    """models/ (and models_eval/) of the object set and camera.json, once per dataset."""
    w, h, K = camera_matrix(cfg)
    clean_stale(out)  # temporaries of a killed earlier run
    for src, name in ((models_dir, "models"), (models_eval_dir, "models_eval")):
        if src is None or (out / name / "models_info.json").is_file():
            continue
        tmp = out / tmp_name(name)
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src, tmp)
        os.replace(tmp, out / name)
    bop.write_camera_json(out / "camera.json", bop.DatasetCamera(w, h, K, cfg.labels.depth_scale))


def write_targets(out: Path, split: str, visib_min: float = 0.1) -> int:
    """The split's targets files from the written scenes: BOP19 (``bop.targets_path``):
    objects with visib_fract >= visib_min, inst_count = their number per image; BOP24
    (``bop.targets_path(..., protocol="bop24")``, 6D detection): every image. Returns the
    number of BOP19 targets."""
    targets = []
    images = []
    for s in sorted(complete_scenes(out / split)):
        sdir = bop.scene_dir(out, split, s)
        gt = bop.read_scene_gt(sdir / "scene_gt.json")
        info = bop.read_scene_gt_info(sdir / "scene_gt_info.json")
        for im_id, poses in gt.items():
            images.append((s, im_id))
            counts: dict[int, int] = {}
            for g, gi in zip(poses, info[im_id]):
                if gi.visib_fract >= visib_min:
                    counts[g.obj_id] = counts.get(g.obj_id, 0) + 1
            targets += [bop.Target(s, im_id, o, n) for o, n in counts.items()]
    bop.write_targets(bop.targets_path(out, split), targets)
    bop.write_targets_bop24(bop.targets_path(out, split, protocol="bop24"), images)
    return len(targets)


def run(jobs: list[SceneJob], workers: int = 1, scheduler: str | None = None,
        progress: Callable[[int], None] | None = None) -> int:
    """Render ``jobs``; progress(n_images) after each image (in process) or each scene
    (Dask). Returns the number of images written."""
    total = 0
    if scheduler is None and workers <= 1:
        for job in jobs:
            total += render_scene(job, on_image=(lambda: progress(1)) if progress else None)
        return total
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
    try:
        with Client(scheduler or cluster) as client:
            futs = [client.submit(render_scene, j, pure=False) for j in jobs]
            for fut in as_completed(futs):
                n = fut.result()
                total += n
                if progress:
                    progress(n)
    finally:
        if cluster is not None:
            cluster.close()
    return total


def plan(out: Path, split: str, n_scenes: int, resume: bool, make_job: Callable[[int], SceneJob]) -> list[SceneJob]:
    """The jobs still to do. Without ``resume`` an existing split with scenes is an error."""
    split_dir = out / split
    done = complete_scenes(split_dir)
    if done and not resume:
        raise FileExistsError(f"{split_dir} already has {len(done)} complete scenes: pass --resume to continue, "
                              f"or choose another --out")
    if split_dir.is_dir():
        for p in split_dir.glob(".*.tmp"):
            shutil.rmtree(p, ignore_errors=True)  # unfinished scenes of a killed run
    return [make_job(s) for s in range(n_scenes) if s not in done]


def elapsed_rate(start: float, n: int) -> float:
    """Images per second since ``start``."""
    return n / max(time.perf_counter() - start, 1e-9)
