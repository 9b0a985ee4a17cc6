"""Scene sampling: object placement in stable poses, distractors, cameras, lights and
materials. Everything is drawn from one numpy Generator per scene, so a scene depends
only on (global seed, scene id).

Frames: the world is the floor frame (z up, floor at z = 0, objects around the origin).
Poses map model to world (R, t mm); cameras are OpenCV cameras given by R_w2c, t_w2c.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import trimesh

from evaluation.geometry.transforms import axis_angle_to_matrix, inv_T, look_at

from .config import DatagenConfig


@dataclass(frozen=True)
class Instance:
    """An annotated object instance.

    Attributes:
        obj_id: object id.
        R: (3, 3) model-to-world rotation.
        t: (3,) model-to-world translation, mm.
        material: its material parameters.
    """

    obj_id: int
    R: np.ndarray
    t: np.ndarray
    material: dict


@dataclass(frozen=True)
class Distractor:
    """An unannotated occluder: a mesh already in world coordinates."""

    vertices: np.ndarray
    faces: np.ndarray
    material: dict


@dataclass(frozen=True)
class Light:
    """A square area light facing down.

    Attributes:
        centre: (3,) centre, mm.
        size: side, mm.
        radiance: (3,) linear RGB radiance.
    """

    centre: np.ndarray
    size: float
    radiance: np.ndarray


@dataclass
class SceneSpec:
    """Everything sampled for one scene.

    Attributes:
        instances: the annotated objects.
        distractors: the unannotated occluders.
        lights: the area lights.
        env_radiance: environment radiance.
        floor_texture: the floor's texture image.
        wall_texture: the walls' texture image.
        texture_scale: texture scale.
        cameras: (R_w2c (3, 3), t_w2c (3,) mm) per image.
    """

    instances: list[Instance]
    distractors: list[Distractor]
    lights: list[Light]
    env_radiance: float
    floor_texture: np.ndarray
    wall_texture: np.ndarray
    texture_scale: float
    cameras: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)


@lru_cache(maxsize=256)
def _stable_poses_cached(vertices: bytes, faces: bytes, nv: int, nf: int):
    v = np.frombuffer(vertices, np.float64).reshape(nv, 3)
    f = np.frombuffer(faces, np.int64).reshape(nf, 3)
    mesh = trimesh.Trimesh(v, f, process=True)
    T, p = trimesh.poses.compute_stable_poses(mesh, sigma=0.0, n_samples=1, threshold=0.01)
    if len(T) == 0:  # degenerate hulls: rest on the lowest point as given
        T, p = np.eye(4)[None], np.ones(1)
    return np.asarray(T), np.asarray(p) / np.sum(p)


def stable_poses(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Resting poses of a mesh on the plane z = 0 (trimesh's quasi-static analysis on the
    convex hull; cached).

    Args:
        vertices: (n, 3) vertices, mm.
        faces: (m, 3) vertex indices.

    Returns:
        (k, 4, 4) transforms and (k,) their probabilities (summing to 1).
    """
    v = np.ascontiguousarray(vertices, np.float64)
    f = np.ascontiguousarray(faces, np.int64)
    return _stable_poses_cached(v.tobytes(), f.tobytes(), len(v), len(f))


def rot_z(a: float) -> np.ndarray:
    """Rotation by a (rad) about z."""
    return axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.array([a]))[0]


def _material(rng: np.random.Generator, cfg: DatagenConfig) -> dict:
    m = cfg.materials
    g = rng.uniform(*m.grey)
    colour = np.clip(g * (1 + rng.uniform(-m.tint, m.tint, 3)), 0, 1)
    return {"base_color": colour.tolist(), "roughness": float(rng.uniform(*m.roughness)),
            "specular": float(rng.uniform(*m.specular)), "metallic": float(rng.uniform(*m.metallic))}


def _pack(rng: np.random.Generator, radii: list[float], area: float, gap: float, tries: int = 200
          ) -> list[np.ndarray | None]:
    """Non-overlapping disc centres (xy mm) for footprints of ``radii`` inside a disc of
    radius ``area`` (largest first); None for a footprint that does not fit."""
    order = np.argsort(radii)[::-1]
    placed: list[tuple[np.ndarray, float]] = []
    out: list[np.ndarray | None] = [None] * len(radii)
    for i in order:
        r = radii[i]
        for _ in range(tries):
            rho = area * np.sqrt(rng.uniform())
            phi = rng.uniform(0, 2 * np.pi)
            c = np.array([rho * np.cos(phi), rho * np.sin(phi)])
            if all(np.linalg.norm(c - c2) > r + r2 + gap for c2, r2 in placed):
                placed.append((c, r))
                out[i] = c
                break
    return out


def sample_scene(rng: np.random.Generator, cfg: DatagenConfig, models: dict[int, tuple[np.ndarray, np.ndarray]],
                 obj_ids: list[int], n_images: int) -> SceneSpec:
    """Sample a scene: objects in stable poses with random yaw on the floor without
    interpenetration (disjoint vertical cylinders around their footprints), distractors,
    lights, materials, textures and ``n_images`` cameras.

    Args:
        rng: the random generator.
        cfg: the datagen configuration.
        models: obj_id -> (vertices (n, 3) mm, faces (m, 3)).
        obj_ids: the objects to place.
        n_images: the number of cameras.

    Returns:
        The scene.
    """
    from .textures import texture

    oc = cfg.objects
    # at most max_instances of each id: fewer instances than per_scene asks when the ids
    # cannot fill it (generate() says so once)
    n_inst = min(int(rng.integers(oc.per_scene[0], oc.per_scene[1] + 1)), len(obj_ids) * oc.max_instances)
    counts: dict[int, int] = {}
    chosen: list[int] = []
    while len(chosen) < n_inst:
        i = int(rng.choice(obj_ids))
        if counts.get(i, 0) < oc.max_instances:
            counts[i] = counts.get(i, 0) + 1
            chosen.append(i)
    posed = []
    for i in chosen:
        v, f = models[i]
        Ts, ps = stable_poses(v, f)
        T = Ts[rng.choice(len(Ts), p=ps)]
        R = rot_z(rng.uniform(0, 2 * np.pi)) @ T[:3, :3]
        pv = v @ R.T
        t = np.array([0.0, 0.0, -pv[:, 2].min()])
        xy = pv[:, :2]
        centre = (xy.max(0) + xy.min(0)) / 2
        radius = float(np.linalg.norm(xy - centre, axis=1).max())
        posed.append((i, R, t - np.append(centre, 0.0), radius))
    n_dis = int(rng.integers(oc.distractors[0], oc.distractors[1] + 1))
    dis_meshes = []
    for _ in range(n_dis):
        s = rng.uniform(*oc.distractor_size, 3)
        kind = rng.integers(3)
        if kind == 0:
            m = trimesh.creation.box(extents=s)
        elif kind == 1:
            m = trimesh.creation.cylinder(radius=s[0] / 2, height=s[2], sections=32)
        else:
            m = trimesh.creation.icosphere(subdivisions=2, radius=s[0] / 2)
        v = np.asarray(m.vertices) @ rot_z(rng.uniform(0, 2 * np.pi)).T
        v[:, 2] -= v[:, 2].min()
        dis_meshes.append((v, np.asarray(m.faces), float(np.linalg.norm(v[:, :2], axis=1).max())))
    radii = [p[3] for p in posed] + [d[2] for d in dis_meshes]
    centres = _pack(rng, radii, oc.area_radius, oc.gap)
    instances = []
    for (i, R, t, _), c in zip(posed, centres[: len(posed)]):
        if c is not None:
            instances.append(Instance(i, R, t + np.append(c, 0.0), _material(rng, cfg)))
    distractors = []
    for (v, f, _), c in zip(dis_meshes, centres[len(posed):]):
        if c is not None:
            distractors.append(Distractor(v + np.append(c, 0.0), f, _material(rng, cfg)))
    lc = cfg.lights
    lights = []
    for _ in range(int(rng.integers(lc.area_lights[0], lc.area_lights[1] + 1))):
        c = np.array([*rng.uniform(-800, 800, 2), rng.uniform(*lc.area_height)])
        rad = rng.uniform(*lc.area_radiance) * (1 + rng.uniform(-lc.tint, lc.tint, 3))
        lights.append(Light(c, float(rng.uniform(*lc.area_size)), rad))
    spec = SceneSpec(instances=instances, distractors=distractors, lights=lights,
                     env_radiance=float(rng.uniform(*lc.env_radiance)),
                     floor_texture=texture(rng, cfg.room.texture_size),
                     wall_texture=texture(rng, cfg.room.texture_size),
                     texture_scale=float(rng.uniform(*cfg.room.texture_scale)))
    target = np.mean([inst.t for inst in instances], axis=0) if instances else np.zeros(3)
    spec.cameras = [sample_camera(rng, cfg, target) for _ in range(n_images)]
    return spec


def sample_camera(rng: np.random.Generator, cfg: DatagenConfig, target: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A camera on the shell around ``target`` (config distance and elevation ranges,
    any azimuth), looking at a jittered target, rotated in-plane.

    Args:
        rng: the random generator.
        cfg: the datagen configuration.
        target: (3,) world point, mm.

    Returns:
        R_w2c (3, 3) and t_w2c (3,) mm.
    """
    cc = cfg.camera
    d = rng.uniform(*cc.distance)
    el = np.deg2rad(rng.uniform(*cc.elevation))
    az = rng.uniform(0, 2 * np.pi)
    aim = target + rng.normal(0, cc.look_at_jitter / np.sqrt(3), 3) * [1, 1, 0.5]
    eye = aim + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    T_w2c = inv_T(look_at(eye, aim))
    R, t = T_w2c[:3, :3], T_w2c[:3, 3]
    roll = rot_z(np.deg2rad(rng.uniform(*cc.inplane)))  # about the camera's optical axis
    return roll @ R, roll @ t
