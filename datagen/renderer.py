"""Physically based RGB rendering with Mitsuba 3 (path tracing).

A scene is built once (``mi.load_dict``) from a SceneSpec and then re-rendered for each
camera by updating only ``sensor.to_world`` through ``mi.traverse``. Variant: ``auto``
picks cuda_ad_rgb on a GPU, llvm_ad_rgb when libLLVM is available (Debian libllvm19),
else scalar_rgb.

Camera (OpenCV intrinsics, measured on Mitsuba 3.9): fov_axis 'x', fov = 2 atan(W / 2 fx),
principal_point_offset_x = (W/2 - cx) / W, _y = (H/2 - cy) / H, to_world =
T_world_cam(OpenCV) diag(-1, -1, 1, 1). Mitsuba's pinhole has square pixels: fy = fx.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from .sampler import SceneSpec

_VARIANT: str | None = None


def select_variant(requested: str = "auto") -> str:
    """Set (once per process) and return the Mitsuba variant.

    Args:
        requested: a Mitsuba variant name, or ``auto`` (see the module docstring); ignored
            once a variant has been set.

    Returns:
        The variant in use.
    """
    global _VARIANT
    import mitsuba as mi

    if _VARIANT is not None:
        return _VARIANT
    if requested != "auto":
        mi.set_variant(requested)
    else:
        import drjit as dr

        for name, backend in (("cuda_ad_rgb", dr.JitBackend.CUDA), ("llvm_ad_rgb", dr.JitBackend.LLVM)):
            if name in mi.variants() and dr.has_backend(backend):
                mi.set_variant(name)
                break
        else:
            mi.set_variant("scalar_rgb")
    _VARIANT = mi.variant()
    return _VARIANT


def set_threads(n: int) -> None:
    """Limit Mitsuba/Dr.Jit worker threads (for several workers on one machine)."""
    import drjit as dr

    dr.set_thread_count(max(1, int(n)))


def write_mitsuba_ply(path: Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None) -> None:
    """Write a binary little-endian PLY for Mitsuba (float32 positions and colours).

    Args:
        path: the PLY file.
        vertices: (n, 3) positions, mm.
        faces: (m, 3) vertex indices of the triangles.
        colors: optional (n, 3) vertex colours in [0, 1].
    """
    v = np.asarray(vertices, "<f4")
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {len(v)}",
            "property float x", "property float y", "property float z"]
    cols = [v]
    if colors is not None:
        head += ["property float r", "property float g", "property float b"]
        cols.append(np.asarray(colors, "<f4"))
    head += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    rec = np.concatenate(cols, axis=1).astype("<f4")
    f = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    f["n"], f["i"] = 3, faces
    path.write_bytes(("\n".join(head) + "\n").encode() + rec.tobytes() + f.tobytes())


def _T(M: np.ndarray):
    import mitsuba as mi

    return mi.ScalarTransform4f(np.asarray(M, np.float64).tolist())


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return M


def srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear RGB (H, W, 3) float -> sRGB uint8 (IEC 61966-2-1 transfer function)."""
    x = np.clip(np.nan_to_num(linear, nan=0.0), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


class MitsubaRenderer:
    """Path tracer of one scene at a time, reused across scenes and images of a worker.

    Args:
        width: image width, px.
        height: image height, px.
        K: (3, 3) intrinsic matrix, px, with fx = fy.
        spp: samples per pixel.
        max_depth: the longest light path.
        variant: Mitsuba variant (:func:`select_variant`).
        face_normals: flat shading (CAD parts) instead of smooth vertex normals, for models
            without vertex colours.
        rr_depth: path depth from which Russian roulette starts.
        sampler: Mitsuba sampler plugin (``independent``, ``stratified``, ``multijitter``,
            ``ldsampler``, ``orthogonal``).
        denoise: ``render.denoise`` (``True``, ``False`` or ``"auto"``, :mod:`datagen.denoise`).
        denoise_quality: OIDN's filter quality (``high``, ``balanced``, ``fast``).
        env_sampling_weight: the environment's share of light samples against 1 for the
            area lights (``render.env_sampling_weight``); None: 0 when the room has walls,
            else 1.
    """

    def __init__(self, width: int, height: int, K: np.ndarray, spp: int, max_depth: int = 6,
                 variant: str = "auto", face_normals: bool = True, rr_depth: int = 5,
                 sampler: str = "independent", denoise: bool | str = False, denoise_quality: str = "high",
                 env_sampling_weight: float | None = None) -> None:
        from . import denoise as dn

        select_variant(variant)
        self.width, self.height, self.K = int(width), int(height), np.asarray(K, float)
        self.spp, self.max_depth, self.face_normals = int(spp), int(max_depth), face_normals
        self.rr_depth, self.sampler = int(rr_depth), sampler
        self.env_sampling_weight = env_sampling_weight
        self._denoise = dn.load(denoise, denoise_quality)
        self._dir = tempfile.TemporaryDirectory(prefix="prima6d-mi-")
        self._model_files: dict[int, Path] = {}
        self._scene = None
        self._params = None
        self._aov = None  # the AOV integrator of the denoiser's pass

    def model_file(self, obj_id: int, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> Path:
        """Mitsuba-ready PLY of a model, written once per worker.

        Args:
            obj_id: object id (the cache key: later calls reuse the file and ignore the
                arrays).
            vertices: (n, 3) vertices, mm.
            faces: (m, 3) triangles.
            colors: (n, 3) vertex colours in [0, 1], or None.

        Returns:
            The PLY file (in the renderer's temporary folder).
        """
        if obj_id not in self._model_files:
            p = Path(self._dir.name) / f"obj_{obj_id:06d}.ply"
            write_mitsuba_ply(p, vertices, faces, colors)
            self._model_files[obj_id] = p
        return self._model_files[obj_id]

    def _sensor(self) -> dict:
        W, H, K = self.width, self.height, self.K
        return {
            "type": "perspective", "fov_axis": "x", "fov": math.degrees(2 * math.atan(W / (2 * K[0, 0]))),
            "principal_point_offset_x": (W / 2 - K[0, 2]) / W, "principal_point_offset_y": (H / 2 - K[1, 2]) / H,
            "near_clip": 10.0, "far_clip": 20000.0,
            "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
            "sampler": {"type": self.sampler, "sample_count": self.spp},
        }

    def build(self, spec: SceneSpec, models: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray | None]],
              floor_size: float, wall_height: float, walls: bool) -> None:
        """Build the Mitsuba scene of ``spec`` (objects, distractors, room, lights), replacing
        the previous one.

        Args:
            spec: the sampled scene.
            models: ``{obj_id: (vertices (n, 3) mm, faces (m, 3), vertex colours (n, 3) in
                [0, 1] or None)}`` for every object of ``spec.instances``.
            floor_size: side of the square floor, mm.
            wall_height: height of the walls, mm.
            walls: add the four walls.
        """
        import mitsuba as mi

        path = {"type": "path", "max_depth": self.max_depth, "rr_depth": self.rr_depth}
        d: dict = {"type": "scene", "integrator": path, "sensor": self._sensor()}
        if spec.env_radiance > 0:
            # In a closed room the environment is seen only through the open top: next-event
            # samples of it (uniform on the sphere) mostly hit a wall, while BSDF samples find
            # it, so by default it gets none (MIS then weighs its BSDF-sampled hits by 1).
            w = self.env_sampling_weight
            d["env"] = {"type": "constant", "radiance": {"type": "rgb", "value": spec.env_radiance},
                        "sampling_weight": float((0.0 if walls else 1.0) if w is None else w)}
        for k, inst in enumerate(spec.instances):
            v, f, col = models[inst.obj_id]
            m = inst.material
            base = ({"type": "mesh_attribute", "name": "vertex_color"} if col is not None
                    else {"type": "rgb", "value": m["base_color"]})
            d[f"obj{k}"] = {"type": "ply", "filename": str(self.model_file(inst.obj_id, v, f, col)),
                            "face_normals": self.face_normals and col is None,
                            "to_world": _T(_pose(inst.R, inst.t)),
                            "bsdf": {"type": "principled", "base_color": base, "roughness": m["roughness"],
                                     "specular": m["specular"], "metallic": m["metallic"]}}
        scene_dir = Path(self._dir.name) / "scene"
        scene_dir.mkdir(exist_ok=True)
        for k, dis in enumerate(spec.distractors):
            p = scene_dir / f"distractor{k}.ply"
            write_mitsuba_ply(p, dis.vertices, dis.faces)
            d[f"dis{k}"] = {"type": "ply", "filename": str(p), "face_normals": True,
                            "bsdf": {"type": "principled", "base_color": {"type": "rgb", "value": dis.material["base_color"]},
                                     "roughness": dis.material["roughness"]}}
        reps = floor_size / spec.texture_scale
        for name, tex, M in room_quads(floor_size, wall_height, walls):
            img = spec.floor_texture if name == "floor" else spec.wall_texture
            d[name] = {"type": "rectangle", "to_world": _T(M),
                       "bsdf": {"type": "principled", "roughness": 0.6,
                                "base_color": {"type": "bitmap", "data": mi.TensorXf(img), "raw": True,
                                               "to_uv": mi.ScalarTransform4f().scale([reps, reps * tex, 1])}}}
        if spec.lights:
            # All panels form ONE emitter: with several area emitters Mitsuba 3.9 orders them
            # by memory address, so the same scene and seed gave different images per build.
            quads = [quad_mesh(_pose(np.diag([1.0, -1.0, -1.0]), li.centre)
                               @ np.diag([li.size / 2, li.size / 2, 1.0, 1.0])) for li in spec.lights]
            v = np.concatenate([q[0] for q in quads])
            f = np.concatenate([q[1] + 4 * k for k, q in enumerate(quads)])
            p = scene_dir / "lights.ply"
            write_mitsuba_ply(p, v, f)
            radiance = np.mean([li.radiance for li in spec.lights], axis=0)
            d["lights"] = {"type": "ply", "filename": str(p), "face_normals": True,
                           "emitter": {"type": "area", "radiance": {"type": "rgb", "value": radiance.tolist()}}}
        self._scene = mi.load_dict(d)
        self._params = mi.traverse(self._scene)

    def render(self, R_w2c: np.ndarray, t_w2c: np.ndarray, seed: int) -> np.ndarray:
        """Render the built scene (:meth:`build`) from one camera.

        Args:
            R_w2c: (3, 3) world-to-camera rotation.
            t_w2c: (3,) world-to-camera translation, mm.
            seed: sampler seed (its low 31 bits are used).

        Returns:
            (H, W, 3) uint8 sRGB image (denoised when the renderer denoises).
        """
        return srgb8(self.render_linear(R_w2c, t_w2c, seed))

    def render_linear(self, R_w2c: np.ndarray, t_w2c: np.ndarray, seed: int) -> np.ndarray:
        """:meth:`render` before the sRGB transfer: (H, W, 3) float32 linear RGB radiance."""
        color = self.render_raw(R_w2c, t_w2c, seed)
        return self._denoise(color, self.render_aovs(R_w2c, t_w2c, seed)) if self._denoise else color

    def render_raw(self, R_w2c: np.ndarray, t_w2c: np.ndarray, seed: int) -> np.ndarray:
        """The path tracer's (H, W, 3) float32 linear RGB, never denoised."""
        import mitsuba as mi

        self._set_camera(R_w2c, t_w2c)
        return np.array(mi.render(self._scene, spp=self.spp, seed=int(seed) & 0x7FFFFFFF))[..., :3].copy()

    def render_aovs(self, R_w2c: np.ndarray, t_w2c: np.ndarray, seed: int) -> np.ndarray:
        """The denoiser's (H, W, 6) float32 AOVs (albedo, shading normal) at
        :data:`datagen.denoise.AUX_SPP` samples per pixel."""
        import mitsuba as mi

        from .denoise import AOVS, AUX_SPP

        if self._aov is None:
            self._aov = mi.load_dict({"type": "aov", "aovs": AOVS})
        self._set_camera(R_w2c, t_w2c)
        return np.array(mi.render(self._scene, integrator=self._aov, spp=AUX_SPP, seed=int(seed) & 0x7FFFFFFF))

    def _set_camera(self, R_w2c: np.ndarray, t_w2c: np.ndarray) -> None:
        import mitsuba as mi

        T_wc = np.linalg.inv(_pose(R_w2c, t_w2c)) @ np.diag([-1.0, -1.0, 1.0, 1.0])
        self._params["sensor.to_world"] = mi.Transform4f(T_wc.tolist())
        self._params.update()


def room_quads(floor_size: float, wall_height: float, walls: bool) -> list[tuple[str, float, np.ndarray]]:
    """The room as unit quads [-1, 1]^2 (z = 0, normal +z) mapped to the world.

    The floor is z = 0, centred on the origin; the walls stand on its edges and face inwards.

    Args:
        floor_size: side of the square floor, mm.
        wall_height: height of the walls, mm.
        walls: add the four walls.

    Returns:
        ``(name, texture aspect, to_world (4, 4))`` per quad: ``floor``, then ``wall0..3``.
    """
    h = floor_size / 2
    out = [("floor", 1.0, np.diag([h, h, 1.0, 1.0]))]
    if walls:
        hw = wall_height / 2
        for k in range(4):
            a = k * math.pi / 2
            c, s = math.cos(a), math.sin(a)
            # a wall in the plane through (h c, h s) facing the centre, spanning z in [0, wall_height]
            n = np.array([-c, -s, 0.0])
            u = np.array([s, -c, 0.0])  # right-handed: u x z_up = n
            M = np.eye(4)
            M[:3, 0], M[:3, 1], M[:3, 2] = u * h, np.array([0.0, 0.0, hw]), n
            M[:3, 3] = np.array([h * c, h * s, hw])
            out.append((f"wall{k}", wall_height / floor_size, M))
    return out


def quad_mesh(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (4, 3) mm and faces (2, 3) of a unit quad mapped by ``M`` (for the rasterizer)."""
    corners = np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1]], float)
    return (corners @ M.T)[:, :3], np.array([[0, 1, 2], [0, 2, 3]])
