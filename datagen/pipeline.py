"""``datagen render``: scenes in, BOP dataset out. One scene is one job; jobs run in
this process, on a Dask LocalCluster bound to 127.0.0.1, or on a given scheduler.

Library use: :func:`generate` is the whole command (the CLI only parses and prints);
:func:`setup_scene` samples and builds one scene, :func:`render_image` (or
:func:`render_rgb` and :func:`render_labels`) renders its images one by one, and
:func:`render_scene` composes them and writes a scene folder.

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
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from evaluation import bop
from prima6d_common.tmpfiles import clean_stale, tmp_name

from .config import DatagenConfig, load_config

if TYPE_CHECKING:
    from .labels import ImageLabels, Labeler
    from .renderer import MitsubaRenderer
    from .sampler import SceneSpec

_STATE: dict[str, object] = {}


@dataclass(frozen=True)
class SceneJob:
    """One scene to render (picklable, sent to workers).

    Attributes:
        out: the dataset folder (absolute for Dask workers); the scene goes to
            ``out/split/SCENEID``.
        split: the split folder, e.g. ``train_pbr``.
        scene_id: the scene id; with ``seed`` the only source of the scene's randomness.
        seed: the global seed.
        cfg: the datagen config.
        models_dir: the object set's BOP models folder.
        obj_ids: the objects the scene draws its instances from.
        flat_shading: face normals (CAD parts without vertex colours) instead of smooth ones.
        threads: Mitsuba/Dr.Jit threads (0 = all cores).
        scan: a robot scan sequence (``datagen scan``) instead of random cameras.
    """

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


#: A model ready for rendering and labelling: vertices (n, 3) mm, faces (m, 3), linear-RGB
#: vertex colours (n, 3) in [0, 1] or None, diameter mm.
Model = tuple[np.ndarray, np.ndarray, np.ndarray | None, float]


def load_models(models_dir: str | Path, obj_ids: Iterable[int]) -> dict[int, Model]:
    """Read the models of a BOP models folder, once per process (cached by folder).

    Args:
        models_dir: a BOP models folder (models_info.json, obj_XXXXXX.ply).
        obj_ids: the objects to load.

    Returns:
        obj_id -> :data:`Model` for at least ``obj_ids`` (the process-wide cache of the
        folder, which may hold more objects; do not modify it).
    """
    key = f"models:{models_dir}"
    cache = _STATE.setdefault(key, {})
    infos = bop.read_models_info(Path(models_dir) / "models_info.json")
    for i in obj_ids:
        if i not in cache:
            m = bop.load_model(bop.model_path(models_dir, i))
            col = None
            vc = getattr(m.visual, "vertex_colors", None)
            if m.visual.kind == "vertex" and vc is not None and len(vc) == len(m.vertices):
                col = (np.asarray(vc)[:, :3].astype(np.float32) / 255.0) ** 2.2  # sRGB -> linear
            cache[i] = (np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), col,
                        infos[i].diameter)
    return cache  # type: ignore[return-value]


@dataclass(eq=False)
class Scene:
    """One scene set up by :func:`setup_scene`, ready to render image by image.

    The Mitsuba renderer and the labeler are reused by every scene of a process with the
    same image size and render settings, so a Scene is usable until the next
    :func:`setup_scene` with those settings (then its render functions raise RuntimeError).

    Attributes:
        job: the scene's job (seed, scene id, config, objects).
        spec: the sampled scene in world coordinates (mm): object instances, distractors,
            lights, textures and ``spec.cameras``, one (R_w2c, t_w2c mm) per image.
        width: image width in px.
        height: image height in px.
        K: (3, 3) camera intrinsics in px (fx = fy).
        renderer: the Mitsuba path tracer holding the built scene.
        labeler: the rasterizer of depth, masks, gt_info and primitive images.
        n_surfaces: unannotated surfaces uploaded to the labeler (distractors, room).
        robot: the robot trajectory of a scan sequence (``job.scan``), else None.
        noise_rng: the generator of the depth-sensor noise, drawn image after image.
    """

    job: SceneJob
    spec: SceneSpec
    width: int
    height: int
    K: np.ndarray
    renderer: MitsubaRenderer
    labeler: Labeler
    n_surfaces: int
    robot: bop.RobotScene | None
    noise_rng: np.random.Generator
    _slot: list = field(repr=False)

    @property
    def n_images(self) -> int:
        """Number of images (cameras) of the scene."""
        return len(self.spec.cameras)

    def _check(self, im_id: int) -> None:
        if self._slot[2] is not self:
            raise RuntimeError(f"scene {self.job.scene_id} was replaced by a later setup_scene "
                               "with the same render settings: set it up again")
        if not 0 <= im_id < self.n_images:
            raise IndexError(f"image {im_id} out of range: scene {self.job.scene_id} has "
                             f"{self.n_images} images")


@dataclass(frozen=True)
class RenderedImage:
    """One image of a scene with its labels (see :func:`render_image`).

    Attributes:
        im_id: the image id in the scene.
        rgb: (H, W, 3) uint8 sRGB path-traced image.
        labels: depth (mm), masks, visible masks, gt_info and primitive images.
        poses: model-to-camera poses (mm) of the scene's instances, in instance order.
        R_w2c: (3, 3) world-to-camera rotation.
        t_w2c: (3,) world-to-camera translation in mm.
        depth_noisy: (H, W) depth with sensor noise in mm when ``labels.noise.enabled``, else None.
    """

    im_id: int
    rgb: np.ndarray
    labels: ImageLabels
    poses: list[bop.GtPose]
    R_w2c: np.ndarray
    t_w2c: np.ndarray
    depth_noisy: np.ndarray | None


def setup_scene(job: SceneJob) -> Scene:
    """Sample one scene and build it for rendering (Mitsuba scene, labeler surfaces).

    The scene depends only on ``(job.seed, job.scene_id)`` and the config: objects, lights,
    textures and cameras come from a generator seeded with ``[seed, scene_id]``; a scan
    (``job.scan``) moves the objects onto the robot's table and plans the robot's cameras.

    Args:
        job: the scene to set up; ``job.threads`` > 0 limits Mitsuba's threads.

    Returns:
        The scene, ready for :func:`render_image` (one call per image id).
    """
    from .labels import Labeler
    from .renderer import MitsubaRenderer, quad_mesh, room_quads, set_threads
    from .sampler import sample_scene

    cfg = job.cfg
    w, h, K = camera_matrix(cfg)
    if job.threads:
        set_threads(job.threads)
    models = load_models(job.models_dir, job.obj_ids)
    rc = cfg.render
    key = (f"render:{w}x{h}:{rc.spp}:{rc.max_depth}:{rc.rr_depth}:{rc.sampler}:{rc.denoise}:"
           f"{rc.denoise_quality}:{rc.env_sampling_weight}:{job.flat_shading}:"
           f"{K.tobytes().hex()}")
    if key not in _STATE:  # renderer, labeler, the Scene that holds them
        _STATE[key] = [MitsubaRenderer(w, h, K, rc.spp, rc.max_depth, rc.variant, job.flat_shading,
                                       rc.rr_depth, rc.sampler, rc.denoise, rc.denoise_quality,
                                       rc.env_sampling_weight), Labeler(w, h), None]
    slot = _STATE[key]
    pbr, labeler = slot[0], slot[1]
    rng = np.random.default_rng([job.seed, job.scene_id])
    spec = sample_scene(rng, cfg, {i: models[i][:2] for i in job.obj_ids}, list(job.obj_ids),
                        cfg.images_per_scene)
    robot = None
    if job.scan:
        from .scan import robot_scene, scan_from_config

        spec = shift_scene(spec, np.array([*cfg.scan.table_centre, 0.0]))
        target = np.mean([inst.t for inst in spec.instances], axis=0)
        scan = scan_from_config(np.random.default_rng([job.seed, job.scene_id, 2]), cfg.scan, target,
                                cfg.images_per_scene)
        spec.cameras = scan.cameras
        robot = robot_scene(scan)
    slot[2] = None  # a failed build leaves no usable scene
    room = cfg.room
    pbr.build(spec, {i: models[i][:3] for i in job.obj_ids}, room.floor_size, room.wall_height,
              room.walls)
    for inst in spec.instances:
        v, f, _, diam = models[inst.obj_id]
        labeler.add_model(inst.obj_id, v, f, diam)
    surfaces = [(d.vertices, d.faces) for d in spec.distractors]
    surfaces += [quad_mesh(M)
                 for _, _, M in room_quads(room.floor_size, room.wall_height, room.walls)]
    n_surf = labeler.set_surfaces(surfaces)
    scene = Scene(job, spec, w, h, K, pbr, labeler, n_surf, robot,
                  np.random.default_rng([job.seed, job.scene_id, 1]), slot)
    slot[2] = scene
    return scene


def render_rgb(scene: Scene, im_id: int) -> np.ndarray:
    """Path-trace one image of a scene.

    Args:
        scene: from :func:`setup_scene`.
        im_id: the image (camera) id, 0 <= im_id < ``scene.n_images``.

    Returns:
        (H, W, 3) uint8 sRGB image; its path-tracing seed is :func:`image_seed` of
        ``(job.seed, job.scene_id, im_id)``, so it does not depend on the call order.
    """
    scene._check(im_id)
    R_w2c, t_w2c = scene.spec.cameras[im_id]
    seed = image_seed(scene.job.seed, scene.job.scene_id, im_id)
    return scene.renderer.render(R_w2c, t_w2c, seed)


def render_labels(scene: Scene, im_id: int) -> tuple[list[bop.GtPose], ImageLabels]:
    """Rasterize the labels of one image of a scene (deterministic, order-independent).

    Args:
        scene: from :func:`setup_scene`.
        im_id: the image (camera) id, 0 <= im_id < ``scene.n_images``.

    Returns:
        The instances' model-to-camera poses (mm, instance order) and the image's labels:
        depth in mm, masks, visible masks, gt_info and (``labels.primitives``) primitive images.
    """
    scene._check(im_id)
    R_w2c, t_w2c = scene.spec.cameras[im_id]
    poses = [bop.GtPose(inst.obj_id, R_w2c @ inst.R, R_w2c @ inst.t + t_w2c)
             for inst in scene.spec.instances]
    labels = scene.labeler.label([(p.obj_id, p.R, p.t) for p in poses], scene.n_surfaces, R_w2c,
                                 t_w2c, scene.K, primitives=scene.job.cfg.labels.primitives)
    return poses, labels


def render_image(scene: Scene, im_id: int) -> RenderedImage:
    """Render one image of a scene with all its labels.

    The noisy depth (``labels.noise.enabled``) draws from ``scene.noise_rng``: render the
    images in the order 0, 1, ... to get the dataset's noise (RGB and labels do not depend
    on the order).

    Args:
        scene: from :func:`setup_scene`.
        im_id: the image (camera) id, 0 <= im_id < ``scene.n_images``.

    Returns:
        The image, its labels and poses.
    """
    from .noise import noisy_depth

    poses, labels = render_labels(scene, im_id)
    rgb = render_rgb(scene, im_id)
    nc = scene.job.cfg.labels.noise
    noisy = noisy_depth(labels.depth, nc, scene.noise_rng) if nc.enabled else None
    R_w2c, t_w2c = scene.spec.cameras[im_id]
    return RenderedImage(im_id, rgb, labels, poses, R_w2c, t_w2c, noisy)


def render_scene(job: SceneJob, on_image: Callable[[], None] | None = None) -> int:
    """Render and write one scene: :func:`setup_scene`, then :func:`render_image` for each
    image in order, written to a temporary scene folder renamed when complete.

    Args:
        job: the scene to render; written under ``job.out / job.split``.
        on_image: called after each image is written.

    Returns:
        The scene's number of images.
    """
    from .writer import SceneWriter

    scene = setup_scene(job)
    cfg = job.cfg
    names = {i: f"obj_{i:06d}" for i in job.obj_ids}
    writer = SceneWriter(Path(job.out) / job.split, job.scene_id, cfg.labels.depth_scale,
                         cfg.labels.rgb_format, names)
    for im_id in range(scene.n_images):
        im = render_image(scene, im_id)
        writer.add(im_id, im.rgb, im.labels, im.poses, scene.K, im.R_w2c, im.t_w2c,
                   cfg.labels.depth_exr, im.depth_noisy)
        if on_image:
            on_image()
    if scene.robot is not None:
        bop.write_scene_robot(writer.dir / "scene_robot.json", scene.robot)
    writer.finish()
    return scene.n_images


def shift_scene(spec, offset: np.ndarray):
    """The scene moved by ``offset`` (mm): objects, distractors and lights (the room
    stays centred on the world origin)."""
    import dataclasses

    return dataclasses.replace(
        spec,
        instances=[dataclasses.replace(i, t=i.t + offset) for i in spec.instances],
        distractors=[dataclasses.replace(d, vertices=d.vertices + offset)
                     for d in spec.distractors],
        lights=[dataclasses.replace(li, centre=li.centre + offset) for li in spec.lights])


def complete_scenes(split_dir: Path) -> set[int]:
    """Scene ids whose folder has been renamed to its final name."""
    if not split_dir.is_dir():
        return set()
    return {int(p.name) for p in split_dir.iterdir()
            if p.is_dir() and p.name.isdigit() and len(p.name) == 6}


def write_dataset_files(out: Path, models_dir: Path, models_eval_dir: Path | None,
                        cfg: DatagenConfig) -> None:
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
    cam = bop.DatasetCamera(w, h, K, cfg.labels.depth_scale)
    path = out / "camera.json"
    if path.is_file():  # one camera per dataset (BOP): a split of another camera would misdescribe the others
        old = bop.read_camera_json(path)
        for name, a, b in (("width", old.width, w), ("height", old.height, h), ("depth_scale", old.depth_scale,
                                                                                   cam.depth_scale)):
            if not np.isclose(a, b):
                raise bop.FormatError(path, name, f"the dataset's camera has {name} {a:g}, this run {b:g}; "
                                      f"render into another dataset folder, or with the same camera settings")
        for name, (i, j) in (("fx", (0, 0)), ("fy", (1, 1)), ("cx", (0, 2)), ("cy", (1, 2))):
            if not np.isclose(old.K[i, j], K[i, j], rtol=0, atol=1e-6):
                raise bop.FormatError(path, name, f"the dataset's camera has {name} {old.K[i, j]:g}, this run "
                                      f"{K[i, j]:g}; render into another dataset folder, or with the same "
                                      f"camera settings")
        return
    bop.write_camera_json(path, cam)


def write_targets(out: Path, split: str, visib_min: float = 0.1) -> int:
    """The split's targets files from the written scenes: BOP19 (``bop.targets_path``):
    objects with visib_fract >= visib_min, inst_count = their number per image; BOP24
    (``bop.targets_path(..., protocol="bop24")``, 6D detection): every image. Returns the
    number of BOP19 target instances (the sum of ``inst_count``)."""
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
    return sum(t.inst_count for t in targets)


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
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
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


def plan(out: Path, split: str, n_scenes: int, resume: bool,
         make_job: Callable[[int], SceneJob]) -> list[SceneJob]:
    """The jobs still to do. Without ``resume`` an existing split with scenes is an error."""
    split_dir = out / split
    done = complete_scenes(split_dir)
    if done and not resume:
        raise FileExistsError(f"{split_dir} already has {len(done)} complete scenes: pass --resume "
                              f"to continue, or choose another --dataset")
    if split_dir.is_dir():
        for p in split_dir.glob(".*.tmp"):
            shutil.rmtree(p, ignore_errors=True)  # unfinished scenes of a killed run
    return [make_job(s) for s in range(n_scenes) if s not in done]


def elapsed_rate(start: float, n: int) -> float:
    """Images per second since ``start``."""
    return n / max(time.perf_counter() - start, 1e-9)


@dataclass(frozen=True)
class GenerateSummary:
    """What :func:`generate` wrote.

    Attributes:
        images: images rendered by this call.
        scenes: scenes rendered by this call (``resume`` skips complete ones).
        split_dir: the split folder, ``out / split``.
        targets: BOP19 target instances (the sum of ``inst_count``, as ``evaluate``
            counts targets) written for a test split (``split`` starting with "test"),
            else None.
        warnings: one line per setting the run could not honour (e.g. fewer instances
            per scene than ``objects.per_scene`` asks).
    """

    images: int
    scenes: int
    split_dir: Path
    targets: int | None
    warnings: tuple[str, ...] = ()


def generate(out: str | Path, objects: str = "builtin", obj_ids: list[int] | None = None,
             split: str = "train_pbr", scenes: int = 1,
             config: DatagenConfig | str | Path | None = None, *,
             overrides: Mapping[str, object] | None = None, seed: int = 0, workers: int = 1,
             scheduler: str | None = None, resume: bool = False,
             bop_root: str | Path | None = None, scan: bool = False,
             progress: Callable[[int, int], None] | None = None) -> GenerateSummary:
    """Render a synthetic BOP dataset: ``datagen render`` (and ``datagen scan``) as a function.

    Writes ``out/models`` (and ``models_eval``) of the object set, ``out/camera.json`` and
    one scene folder per scene under ``out/split``, each written to a temporary folder and
    renamed when complete; a test split also gets its targets files. Scene ``s`` depends
    only on ``(seed, s)`` and the config, not on ``workers``.

    Args:
        out: the dataset folder (created if missing).
        objects: the object set: ``builtin``, a BOP dataset name (lmo, tless, ycbv, ...)
            or a path.
        obj_ids: the objects of the set to use (None = all).
        split: the split folder, e.g. ``train_pbr`` or ``test``.
        scenes: number of scenes (ids 0 .. scenes - 1).
        config: a :class:`DatagenConfig`, a YAML file (``configs/datagen/NAME.yaml``) or
            None for the defaults.
        overrides: dotted config overrides such as ``{"render.spp": 16}`` (None values are
            skipped), applied on top of ``config``.
        seed: the global seed.
        workers: Dask worker processes on this machine (1 = render in this process).
        scheduler: an existing Dask scheduler ``tcp://HOST:PORT`` instead of local workers.
        resume: skip complete scenes and redo unfinished ones; without it an existing
            split with complete scenes is an error.
        bop_root: the folder holding BOP datasets (default: ``$BOP_DATASETS``).
        scan: robot-arm scan sequences (``datagen scan``: cameras on a Franka Panda's flange,
            ``scene_robot.json`` per scene) instead of random cameras; the number of frames
            is ``images_per_scene``.
        progress: called as ``progress(images_done, images_total)`` once before rendering
            (with 0) and after each image (in process) or each scene (Dask).

    Returns:
        The counts of what was written.

    Raises:
        ConfigError: an invalid config or override (naming the file and the field).
        KeyError: an unknown object set or object id.
        FileExistsError: ``out / split`` has complete scenes and ``resume`` is False.
    """
    from .objects import sets

    out = Path(out)
    overrides = dict(overrides or {})
    if isinstance(config, DatagenConfig):
        cfg = _override(config, overrides)
    else:
        cfg = load_config(config, **overrides)
    obj_set = sets.resolve(objects, bop_root)
    ids = tuple(obj_set.select(obj_ids))
    warnings = []
    cap = len(ids) * cfg.objects.max_instances
    if cfg.objects.per_scene[1] > cap:
        warnings.append(f"objects.per_scene asks for up to {cfg.objects.per_scene[1]} instances, but {len(ids)} "
                        f"object id(s) x objects.max_instances {cfg.objects.max_instances} allow {cap}: scenes "
                        f"get at most {cap}")
    out.mkdir(parents=True, exist_ok=True)
    n_threads = max(1, (os.cpu_count() or 1) // workers) if workers > 1 else 0
    # absolute paths: Dask workers may run in another working directory
    jobs = plan(out, split, scenes, resume, lambda s: SceneJob(
        str(out.resolve()), split, s, seed, cfg, str(Path(obj_set.models_dir).resolve()), ids,
        obj_set.name == "builtin", n_threads, scan))
    write_dataset_files(out, obj_set.models_dir, obj_set.models_eval_dir, cfg)
    total = len(jobs) * cfg.images_per_scene
    done = 0

    def tick(n: int) -> None:
        nonlocal done
        done += n
        if progress:
            progress(done, total)

    if progress:
        progress(0, total)
    n_images = run(jobs, workers, scheduler, progress=tick)
    targets = write_targets(out, split) if split.startswith("test") else None
    return GenerateSummary(n_images, len(jobs), out / split, targets, tuple(warnings))


def _override(cfg: DatagenConfig, overrides: dict[str, object]) -> DatagenConfig:
    """``cfg`` with dotted overrides applied (None values skipped), validated again."""
    from prima6d_common.config import ConfigError, validate

    overrides = {k: v for k, v in overrides.items() if v is not None}
    if not overrides:
        return cfg
    data = cfg.model_dump()
    for key, value in overrides.items():
        *parents, leaf = key.split(".")
        node = data
        for k in parents:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise ConfigError(f"config: field '{k}': expected a mapping")
        node[leaf] = value
    return validate(DatagenConfig, data, "config")
