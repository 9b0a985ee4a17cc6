"""Training crops rendered on the fly (``data.source: online``): every sample is a fresh
random pose of the object under random lights and materials on a random background, with
exact primitive and keypoint targets of the same pose; nothing is written to disk.

Route, ``data.online.sheets_per_render`` *sheets* per render call:

- The camera of ``data.online`` (width, height, fx, principal point at the centre) sees
  up to a dozen instances of the object. Each instance has its own rotation (uniform on
  SO(3), or a stable resting pose seen from a random elevation and azimuth) and depth
  (``data.online.distance``), placed by dart throwing so that no two instances' image
  footprints (object and primitive, projected, plus a margin) overlap.
- pyrender (headless on EGL; Mesa's llvmpipe without a GPU) renders the RGBA of the
  sheets: metallic-roughness materials drawn from ``data.online.materials`` (as ``datagen
  render``'s parts), 1-3 directional lights of random direction and intensity, ambient
  light, transparent background, antialiased by supersampling (``data.online.supersample``:
  drawn at s x the resolution, one sample per pixel, and box-filtered down). The sheets of
  one call lie side by side in its framebuffer, each placed and clipped by an edited
  vertex shader (:data:`_VERT_EDITS`), so each is the camera's image of its own poses, as
  if drawn alone; they share the lights and the 3 materials (instance k of every sheet has
  material k mod 3) and pyrender's fixed cost per call.
- Optionally (``data.online.distractors``), other objects of the dataset are drawn as
  neighbours in the instances' crops, beside or wholly behind them
  (:func:`distractor_poses`): in the RGBA only, never over an instance.
- The rasterizer of ``datagen render``'s labels (:class:`datagen.labels.Labeler`,
  :mod:`evaluation.raster`) renders the x/y/z primitives of a sheet's instances, one call
  per axis; each instance's targets are its own labels only.
- Each instance is then cropped as :class:`model.data.CropDataset` crops a dataset
  instance: :func:`model.crop.crop_box` around its box (the bbox of its projected model,
  which is its visible box: nothing occludes it) with the shift and zoom jitter, bilinear
  resampling to ``crop_size``; the same box maps its projected 3 x 14 keypoints. Its RGBA
  crop is composited on a background patch, then ``data.augment`` runs (patches over the
  object stand for occluders).

So a crop has the real camera's off-axis perspective and resolution, and batching the
instances of sheets amortizes pyrender's fixed cost per call. :class:`OnlineCrops` draws
the next sheets before it crops the current ones: llvmpipe rasterizes them in its own
threads meanwhile (:meth:`SheetRenderer.start`, :meth:`SheetRenderer.finish`), and hands
the crops out through a shuffle buffer of ``data.online.shuffle`` crops, so that a batch
mixes many calls' lights and materials. The rates are ``benchmarks/online_source.py``'s
(docs/model.md).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.utils.data import IterableDataset, get_worker_info  # noqa: E402

from datagen.augment import IMAGE_SUFFIXES  # noqa: E402
from datagen.labels import PRIMITIVE_ID, Labeler, box_mesh  # noqa: E402
from datagen.sampler import stable_poses  # noqa: E402
from datagen.textures import texture  # noqa: E402
from evaluation import bop  # noqa: E402
from evaluation.errors import hull_points, project, transform  # noqa: E402
from evaluation.geometry import primitive as P  # noqa: E402
from evaluation.geometry.symmetry import canonical_rotations, symmetry_transforms  # noqa: E402
from evaluation.geometry.transforms import axis_angle_to_matrix, make_T  # noqa: E402
from prima6d_common.errors import UserError  # noqa: E402

from .config import DataConfig, OnlineConfig  # noqa: E402
from .crop import crop_box, crop_image, to_crop  # noqa: E402
from .data import crop_item, keypoint_targets, load_augmenter  # noqa: E402

__all__ = ["OnlineCrops", "Sheet", "SheetRenderer", "background_files", "distractor_poses", "random_rotations",
           "sheet_poses"]


#: Candidate instances per render, and the free margin around each footprint (fraction of
#: its size on every side, so that a crop rarely shows a neighbour).
TRIES, MARGIN = 48, 0.15
NEAR, FAR = 10.0, 10000.0  # mm: the clipping planes of the render
Z = np.array([0.0, 0.0, 1.0])


class OnlineConfigError(UserError, ValueError):
    """A value of ``data.online`` that cannot work (named in the message)."""


def camera_matrix(cfg: OnlineConfig) -> np.ndarray:
    """(3, 3) K of the sheet camera: fx = fy, principal point at the image centre (px)."""
    return np.array([[cfg.fx, 0.0, cfg.width / 2], [0.0, cfg.fx, cfg.height / 2], [0.0, 0.0, 1.0]])


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) rotations uniform on SO(3) (normalized Gaussian quaternions)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def stable_rotations(rng: np.random.Generator, n: int, rests: np.ndarray, probs: np.ndarray,
                     elevation: tuple[float, float]) -> np.ndarray:
    """Model-to-camera rotations of an object resting on a table, seen from a random
    elevation and azimuth, with a random in-plane roll of +-30 deg.

    Args:
        rng: the random generator.
        n: the number of rotations.
        rests: (k, 4, 4) stable poses on the table.
        probs: (k,) their probabilities.
        elevation: (min, max) camera elevation, deg.

    Returns:
        (n, 3, 3) rotations.
    """
    rest = rests[rng.choice(len(rests), size=n, p=probs)][:, :3, :3]
    yaw = axis_angle_to_matrix(Z, rng.uniform(0, 2 * np.pi, n))
    el = np.deg2rad(rng.uniform(*elevation, n))
    roll = axis_angle_to_matrix(Z, rng.uniform(-np.pi / 6, np.pi / 6, n))
    # world (z up) -> camera of an OpenCV camera at (0, -cos el, sin el) looking at the
    # origin with z up in the image (evaluation.geometry.transforms.look_at, in closed form)
    s, c, o, i = np.sin(el), np.cos(el), np.zeros(n), np.ones(n)
    look = np.stack([np.stack([i, o, o], -1), np.stack([o, -s, -c], -1), np.stack([o, c, -s], -1)], 1)
    return roll @ look @ yaw @ rest


@dataclass
class Sheet:
    """One render of a sheet of instances.

    Attributes:
        R: (n, 3, 3) model-to-camera rotations.
        t: (n, 3) model-to-camera translations, mm.
        K: (3, 3) intrinsic matrix, px.
        rgba: (H, W, 4) uint8 image, colour premultiplied by alpha, alpha 0 off the objects
            (None until :meth:`SheetRenderer.finish`).
        prim_labels: (3 axes, H, W) int32 primitive labels: 2 i on instance i's cube,
            2 i + 1 on its bar, -1 elsewhere.
        boxes: (n, 4) int (x, y, w, h), the bbox of each projected model (BOP bbox_obj).
        distractors: the number of neighbours drawn (other objects, beside or behind the
            instances: :func:`distractor_poses`).
    """

    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    rgba: np.ndarray | None
    prim_labels: np.ndarray
    boxes: np.ndarray  # (n, 4) int (x, y, w, h): bbox of the projected model (BOP bbox_obj)
    distractors: int = 0


def _footprint(points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 4) float (u0, v0, u1, v1) px: image bounds of model points (m, 3) at pose(s)
    R (..., 3, 3), t (..., 3)."""
    uv = project(transform(R, t, points), K)
    return np.concatenate([uv.min(-2), uv.max(-2)], -1)


def _overlaps(fp: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(k,) bool: whether the bounds fp (4,) overlap each of boxes (k, 4), all (u0, v0, u1, v1)."""
    return (fp[0] < boxes[:, 2]) & (boxes[:, 0] < fp[2]) & (fp[1] < boxes[:, 3]) & (boxes[:, 1] < fp[3])


def sheet_poses(rng: np.random.Generator, cfg: OnlineConfig, extent: np.ndarray,
                rotations: np.ndarray | None = None, tries: int = TRIES, margin: float = MARGIN,
                symmetries: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Poses of one sheet, by dart throwing.

    Each of ``tries`` candidates has its rotation, a depth (camera z) uniform in
    ``cfg.distance`` and the model origin at an image point uniform over the image. A
    candidate is kept when its footprint (the image bounds of ``extent``, grown by
    ``margin`` x its size on every side) lies inside the image and overlaps no kept one.

    Args:
        rng: the random generator.
        cfg: the ``data.online`` configuration (camera, distances).
        extent: (k, 3) points bounding object and primitive, mm.
        rotations: (tries, 3, 3) candidate rotations; None for uniform ones.
        tries: the number of candidates.
        margin: footprint growth, a fraction of its size.
        symmetries: (m, 3, 3) symmetry rotations; each rotation is first replaced by the
            representative of its symmetry class (``canonical_rotations`` at its
            translation): the same object surface, targets that the crop determines.

    Returns:
        (R (n, 3, 3), t (n, 3) mm), n >= 0 (0 when nothing fits).
    """
    K = camera_matrix(cfg)
    Kinv = np.linalg.inv(K)
    Rs = random_rotations(rng, tries) if rotations is None else rotations
    z = rng.uniform(*cfg.distance, tries)
    uv1 = np.stack([rng.uniform(0, cfg.width, tries), rng.uniform(0, cfg.height, tries), np.ones(tries)], 1)
    ts = z[:, None] * (uv1 @ Kinv.T)
    if symmetries is not None:
        Rs = canonical_rotations(Rs, symmetries, ts)
    fp = _footprint(extent, Rs, ts, K)  # (tries, 4)
    g = margin * (fp[:, 2:] - fp[:, :2])
    fp = np.concatenate([fp[:, :2] - g, fp[:, 2:] + g], 1)
    ok = ((extent @ Rs[:, 2, :, None])[..., 0] + ts[:, 2:]).min(1) >= NEAR  # not behind the near plane
    ok &= (fp[:, 0] >= 0) & (fp[:, 1] >= 0) & (fp[:, 2] <= cfg.width) & (fp[:, 3] <= cfg.height)
    keep: list[int] = []
    for k in np.flatnonzero(ok):  # greedy, in candidate order
        if keep and _overlaps(fp[k], fp[keep]).any():
            continue
        keep.append(int(k))
    return Rs[keep].reshape(-1, 3, 3), ts[keep].reshape(-1, 3)


def distractor_poses(rng: np.random.Generator, cfg: OnlineConfig, boxes: np.ndarray, zmax: np.ndarray,
                     hulls: list[np.ndarray], tries: int = 8) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Neighbours of a sheet's instances: other objects in their crops, never in front of
    them.

    With probability ``cfg.distractors`` per instance, up to ``tries`` candidates are drawn:
    a model of ``hulls``, a uniform rotation, a depth uniform in ``cfg.distance``, and an
    image position uniform over the instance's crop square (side 1.2 x the box's longer
    side) grown by half the neighbour's own bounds. The first candidate is kept that lies
    wholly behind (camera z) every instance whose box, grown by 2 px, its bounds overlap.
    So a neighbour shows in the crop, beside or behind the instance, but never hides it:
    each instance's pixels are those of the sheet without neighbours.

    Args:
        rng: the random generator.
        cfg: the ``data.online`` configuration.
        boxes: (n, 4) float (u0, v0, u1, v1) px, the image bounds of each instance's model.
        zmax: (n,) the largest camera z of each instance's model, mm.
        hulls: per distractor model, (k, 3) points whose hull bounds it, mm.
        tries: candidates per instance.

    Returns:
        ``[(model index, R (3, 3), t (3,) mm), ...]``.
    """
    if not hulls or cfg.distractors <= 0:
        return []
    K = camera_matrix(cfg)
    Kinv = np.linalg.inv(K)
    grown = boxes + np.array([-2.0, -2.0, 2.0, 2.0])
    out = []
    for b in boxes:
        if rng.random() >= cfg.distractors:
            continue
        centre, side = 0.5 * (b[:2] + b[2:]), 1.2 * (b[2:] - b[:2]).max()
        for _ in range(tries):
            j = int(rng.integers(len(hulls)))
            R = random_rotations(rng, 1)[0]
            z = rng.uniform(*cfg.distance)
            fp = _footprint(hulls[j], R, z * (Kinv @ np.r_[centre, 1.0]), K)
            reach = 0.5 * side + 0.5 * (fp[2:] - fp[:2])
            t = z * (Kinv @ np.r_[centre + rng.uniform(-1, 1, 2) * reach, 1.0])
            zs = hulls[j] @ R[2] + t[2]
            if zs.min() < NEAR:
                continue
            fp = _footprint(hulls[j], R, t, K)
            over = _overlaps(fp, grown)
            if over.any() and zs.min() <= zmax[over].max():
                continue
            out.append((j, R, t))
            break
    return out


def background_files(entries: list[str], dataset: Path, split: str) -> tuple[bool, list[Path]]:
    """The background sources of ``data.online.backgrounds``.

    Args:
        entries: each ``textures``, ``dataset`` (the RGB images of ``dataset``/``split``)
            or a folder of images.
        dataset: dataset folder.
        split: the split.

    Returns:
        (use procedural textures, image files).

    Raises:
        OnlineConfigError: an unknown entry or a source without any image.
    """
    use_textures, files = False, []
    for e in entries:
        if e == "textures":
            use_textures = True
            continue
        if e == "dataset":
            found = sorted(p for s in bop.list_scenes(dataset, split)
                           for p in (bop.scene_dir(dataset, split, s) / "rgb").glob("*")
                           if p.suffix.lower() in IMAGE_SUFFIXES) if bop.split_dir(dataset, split).is_dir() else []
            where = f"{dataset}/{split}/*/rgb"
        else:
            d = Path(e)
            if not d.is_dir():
                raise OnlineConfigError(f"data.online.backgrounds: '{e}' is neither 'textures', 'dataset' nor a folder")
            found = sorted(p for p in d.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
            where = str(d)
        if not found:
            raise OnlineConfigError(f"data.online.backgrounds: '{e}' has no images ({where})")
        files += found
    return use_textures, files


def _gl_arrays(pyrender, tm) -> tuple[dict, bool]:
    """pyrender ``Primitive`` arrays of a flat-shaded trimesh (positions, normals, indices,
    vertex colours when it has several), and whether it has them."""
    colours = getattr(tm.visual, "vertex_colors", None)
    has = tm.visual.kind == "vertex" and colours is not None and len(np.unique(colours, axis=0)) > 1
    proto = pyrender.Mesh.from_trimesh(tm, smooth=False).primitives[0]
    return {"positions": proto.positions, "normals": proto.normals, "indices": proto.indices,
            "color_0": proto.color_0 if has else None}, has


#: Edits of pyrender's mesh shaders for sheets (:func:`_sheet_shader`): (old, new, count).
_VERT_EDITS = (
    # the bottom row of a sheet instance's pose carries its sheet's place in the framebuffer
    # (:func:`_grid`); the pose is the rest, rigid
    ("void main()\n{\n",
     ("void main()\n{\n    vec4 sheet = vec4(inst_m[0][3], inst_m[1][3], inst_m[2][3], inst_m[3][3]);\n"
      "    mat4 inst = inst_m;\n    inst[0][3] = 0.0; inst[1][3] = 0.0; inst[2][3] = 0.0; inst[3][3] = 1.0;\n"), 1),
    ("M * inst_m", "M * inst", 3),
    # drawn as sheet (0, 0), clipped to it, then moved to its own place: each sheet is the
    # image of the camera with its own principal point, as if rendered alone
    ("    gl_Position = P * V * M * inst * vec4(position, 1);\n",
     ("    gl_Position = P * V * M * inst * vec4(position, 1);\n"
      "    gl_ClipDistance[0] = gl_Position.w + gl_Position.x;\n"
      "    gl_ClipDistance[1] = (sheet.z - 1.0) * gl_Position.w - gl_Position.x;\n"
      "    gl_ClipDistance[2] = gl_Position.w - gl_Position.y;\n"
      "    gl_ClipDistance[3] = gl_Position.y - (1.0 - sheet.w) * gl_Position.w;\n"
      "    gl_Position.xy += sheet.xy * gl_Position.w;\n"), 1),
    ("void main()", "out float gl_ClipDistance[4];\nvoid main()", 1),
)
#: pyrender's mesh.frag loops over point and spot lights even when there are none (the
#: sheets have directional lights only): on llvmpipe the empty loops cost as much as the
#: shading (obj 10: 7.2 -> 4.4 ms of raster per sheet without them)
_FRAG_CUT = ("    for (int i = 0; i < n_point_lights; i++) {", "    color.xyz += base_color.xyz * ambient_light;")


def _sheet_shader(text: str, name: str) -> str:
    """pyrender's mesh shader source (defines applied) edited for sheets; a pyrender whose
    shaders differ from the locked 0.1.45's fails here, not with a wrong image."""
    if name == "mesh.vert":
        for old, new, count in _VERT_EDITS:
            if text.count(old) != count:
                raise RuntimeError(f"pyrender's mesh.vert: expected {count} x {old!r} (not pyrender 0.1.45?)")
            text = text.replace(old, new)
    elif name == "mesh.frag":
        a, b = (text.find(m) for m in _FRAG_CUT)
        if a < 0 or b < a:
            raise RuntimeError("pyrender's mesh.frag: the point and spot light loops not found (not pyrender 0.1.45?)")
        text = text[:a] + text[b:]
    return text


def _grid(n: int) -> tuple[int, int]:
    """(columns, rows) of the framebuffer's grid of n sheets."""
    cols = int(np.ceil(np.sqrt(n)))
    return cols, int(np.ceil(n / cols))


def _sheet_row(j: int, n: int) -> np.ndarray:
    """(4,) the bottom row of sheet j's instance poses (of n sheets in one framebuffer):
    its NDC offset (x, y) from sheet (0, 0) and the NDC size (2 / columns, 2 / rows) of one
    sheet, read by the edited vertex shader (:data:`_VERT_EDITS`)."""
    cols, rows = _grid(n)
    return np.array([2.0 * (j % cols) / cols, -2.0 * (j // cols) / rows, 2.0 / cols, 2.0 / rows])


def _offscreen_renderer(width: int, height: int):
    """A pyrender ``OffscreenRenderer`` of (width, height) px with the sheet shaders
    (:func:`_sheet_shader`) and two methods: ``draw(scene)`` issues the draw calls, and
    ``read()`` returns the image, (height, width, 4) uint8, drawn with one sample per pixel,
    colour read back only.

    pyrender 0.1.45 always draws 4x multisampled and reads the depth back too (then
    linearizes it). On Mesa's llvmpipe, the CPU GL, multisampling made a sheet's draw 3-4x
    slower (many small triangles: 18.4 vs 5.3 ms for 11 hex nuts, 320 x 240), more than
    drawing 2 x 2 supersampled (11.1 ms), which gives the same four samples per pixel and
    antialiases the shading too. (pyrender's OSMesa platform needs a PyOpenGL with
    ``OSMesaCreateContextAttribs``, which the locked one lacks: EGL only.)
    """
    import pyrender
    from OpenGL import GL
    from pyrender.shader_program import ShaderProgram, ShaderProgramCache

    class SheetProgram(ShaderProgram):
        def _load(self, shader_filename):
            return _sheet_shader(super()._load(shader_filename), os.path.basename(shader_filename))

    class Programs(ShaderProgramCache):
        """pyrender's programs, but mesh.vert + mesh.frag built as :class:`SheetProgram`."""

        def __init__(self) -> None:
            super().__init__()
            self._sheet: dict = {}

        def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
            if (vertex_shader, fragment_shader, geometry_shader) != ("mesh.vert", "mesh.frag", None):
                return super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)
            key = tuple(sorted((defines or {}).items()))
            if key not in self._sheet:  # one context per renderer
                self._sheet[key] = SheetProgram(os.path.join(self.shader_dir, vertex_shader),
                                                os.path.join(self.shader_dir, fragment_shader), defines=defines)
            return self._sheet[key]

        def clear(self) -> None:
            super().clear()
            for program in self._sheet.values():
                program.delete()
            self._sheet = {}

    class Renderer(pyrender.Renderer):
        defer = False  # skip the read-back at the end of render() (Offscreen.draw)

        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self._program_cache = Programs()

        def _configure_main_framebuffer(self) -> None:
            dims = (self.viewport_width, self.viewport_height)
            if self._main_fb is not None and self._main_fb_dims != dims:
                self._delete_main_framebuffer()
            if self._main_fb is None:
                cb, db = GL.glGenRenderbuffers(2)
                for rb, fmt in ((cb, GL.GL_RGBA8), (db, GL.GL_DEPTH_COMPONENT24)):
                    GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
                    GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, *dims)
                fb = GL.glGenFramebuffers(1)
                GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
                GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, cb)
                GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, db)
                # pyrender's forward pass draws into _main_fb_ms: here the one framebuffer
                self._main_fb = self._main_fb_ms = fb
                self._main_cb, self._main_db = cb, db
                self._main_fb_dims = dims

        def _delete_main_framebuffer(self) -> None:
            if self._main_fb is not None:
                GL.glDeleteFramebuffers(1, [self._main_fb])
                GL.glDeleteRenderbuffers(2, [self._main_cb, self._main_db])
            self._main_fb = self._main_fb_ms = self._main_cb = self._main_db = None
            self._main_fb_dims = (None, None)

        def _read_main_framebuffer(self, scene, flags):
            if self.defer:
                return None, None
            w, h = self._main_fb_dims
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
            buf = GL.glReadPixels(0, 0, w, h, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE)
            return np.ascontiguousarray(np.frombuffer(buf, np.uint8).reshape(h, w, 4)[::-1]), None

    class Offscreen(pyrender.OffscreenRenderer):
        def _create(self) -> None:
            super()._create()  # leaves the context current; its Renderer holds no GL object yet
            self._renderer = Renderer(self.viewport_width, self.viewport_height)

        def draw(self, scene) -> None:
            """Issue the scene's draw calls and flush: llvmpipe rasterizes in its own threads
            meanwhile, until :meth:`read`."""
            self._platform.make_current()
            for k in range(4):  # the sheet clip planes (_VERT_EDITS)
                GL.glEnable(GL.GL_CLIP_DISTANCE0 + k)
            self._renderer.defer = True  # pyrender's own read-back, skipped
            self._renderer.render(scene, pyrender.RenderFlags.RGBA | pyrender.RenderFlags.OFFSCREEN)
            self._platform.make_uncurrent()

        def read(self) -> np.ndarray:
            """The drawn image, once drawn."""
            self._platform.make_current()
            self._renderer.defer = False
            rgba, _ = self._renderer._read_main_framebuffer(None, None)
            self._platform.make_uncurrent()
            return rgba

    return Offscreen(width, height)


class SheetRenderer:
    """Renders sheets of one object (pyrender for the RGBA, the label rasterizer for the
    primitives). Create it in the process that uses it (a DataLoader worker): it holds an
    EGL context."""

    def __init__(self, mesh_path: Path, diameter: float, cfg: OnlineConfig,
                 symmetries: np.ndarray | None = None, distractors: list[Path] = ()) -> None:
        """``distractors``: the model files of the neighbours (``data.online.distractors``)."""
        import pyrender

        self.cfg, self.diameter, self.symmetries = cfg, diameter, symmetries
        self.K = camera_matrix(cfg)
        self.tm = bop.load_model(mesh_path)
        v = np.asarray(self.tm.vertices, np.float64)
        self.hull = hull_points(v)
        corners = np.concatenate([box_mesh(lo, hi)[0] for lo, hi in P.boxes(diameter)])
        self.extent = np.concatenate([self.hull, corners])
        self.rests = stable_poses(v, np.asarray(self.tm.faces)) if cfg.rotation == "stable" else None
        self.labeler = Labeler(cfg.width, cfg.height)
        self.labeler.add_primitive(0, diameter)
        self._pyrender = pyrender
        ss, (cols, rows) = cfg.supersample, _grid(cfg.sheets_per_render)
        # the framebuffer: a grid of sheets (each moved to its place by the vertex shader)
        self.renderer = _offscreen_renderer(cols * ss * cfg.width, rows * ss * cfg.height)
        self.scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0])
        # pixel x covers [x, x + 1) in both grids (GL's and the rasterizer's), so the
        # supersampled image's camera is K scaled by s (that of sheet (0, 0))
        Ks = np.diag([ss, ss, 1.0]) @ self.K
        cam = pyrender.IntrinsicsCamera(Ks[0, 0], Ks[1, 1], Ks[0, 2], Ks[1, 2], znear=NEAR, zfar=FAR)
        # pyrender's camera looks along its -z with y up: flipping y and z makes the world
        # frame the OpenCV camera frame, so model and light poses are camera-frame poses
        self.scene.add(cam, pose=np.diag([1.0, -1.0, -1.0, 1.0]))
        # the model's vertex arrays, once; each render draws them instanced, one mesh per
        # material group (in pyrender a draw call and its lighting set-up cost ~0.8 ms)
        self._arrays, self.has_colours = _gl_arrays(pyrender, self.tm)
        self.d_hulls, self._d_arrays = [], []
        for path in distractors:
            tm = bop.load_model(path)
            self.d_hulls.append(hull_points(np.asarray(tm.vertices, np.float64)))
            self._d_arrays.append(_gl_arrays(pyrender, tm))
        self._nodes: list = []
        self._lights: list = []

    def _material(self, rng: np.random.Generator, has_colours: bool):
        """A material drawn from ``materials``: grey with a tint (as datagen's parts), or a
        near-white tint multiplying the model's vertex colours."""
        m = self.cfg.materials
        g = rng.uniform(0.7, 1.0) if has_colours else rng.uniform(*m.grey)
        colour = np.clip(g * (1 + rng.uniform(-m.tint, m.tint, 3)), 0, 1)
        return self._pyrender.MetallicRoughnessMaterial(
            baseColorFactor=np.r_[colour, 1.0], metallicFactor=float(rng.uniform(*m.metallic)),
            roughnessFactor=float(rng.uniform(*m.roughness)))

    def _set_scene(self, rng: np.random.Generator, sheets: list) -> None:
        """The instances of all sheets (in up to 3 material groups), lights, ambient and then
        the neighbours (a material per model) of the next render; ``sheets`` as
        :meth:`render_sheets`'s."""
        pr, c = self._pyrender, self.cfg
        for node in self._nodes + self._lights:
            self.scene.remove_node(node)
        self._nodes, self._lights = [], []
        n = len(sheets)

        def poses(R, t, j):
            T = make_T(R, t).reshape(-1, 4, 4)
            T[:, 3] = _sheet_row(j, n)
            return T

        inst = [poses(R, t, j) for j, (R, t, _) in enumerate(sheets)]
        for g in range(min(max(len(T) for T in inst), 3)):  # instance k of each sheet: group k % 3
            prim = pr.Primitive(**self._arrays, material=self._material(rng, self.has_colours),
                                mode=pr.constants.GLTF.TRIANGLES, poses=np.concatenate([T[g::3] for T in inst]))
            self._nodes.append(self.scene.add(pr.Mesh([prim])))
        for _ in range(int(rng.integers(c.lights[0], c.lights[1] + 1))):
            # a direction into the scene from the camera's side (camera frame: z forward);
            # pyrender's directional light shines along its node's -z axis
            d = rng.normal(size=3)
            d[2] = abs(d[2]) + 0.3
            z_axis = -d / np.linalg.norm(d)
            x_axis = np.cross([0.0, 1.0, 0.0], z_axis)
            x_axis = x_axis / np.linalg.norm(x_axis) if np.linalg.norm(x_axis) > 1e-6 else np.array([1.0, 0, 0])
            pose = np.eye(4)
            pose[:3, :3] = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], 1)
            tint = np.clip(1 + rng.uniform(-0.1, 0.1, 3), 0, None)
            light = pr.DirectionalLight(color=tint, intensity=float(rng.uniform(*c.intensity)))
            self._lights.append(self.scene.add(light, pose=pose))
        self.scene.ambient_light = np.full(3, rng.uniform(*c.ambient))
        dis = [(d[0], poses(d[1], d[2], j)) for j, (_, _, ds) in enumerate(sheets) for d in ds]
        for m in sorted({d[0] for d in dis}):
            arrays, colours = self._d_arrays[m]
            prim = pr.Primitive(**arrays, material=self._material(rng, colours), mode=pr.constants.GLTF.TRIANGLES,
                                poses=np.concatenate([T for k, T in dis if k == m]))
            self._nodes.append(self.scene.add(pr.Mesh([prim])))

    def render(self, rng: np.random.Generator) -> list[Sheet]:
        """``sheets_per_render`` new sheets of random poses (each at least one instance),
        drawn in one pyrender call: :meth:`finish` of :meth:`start`.

        Raises:
            OnlineConfigError: the object never fits the image, or renders nothing, at
                the configured distances.
        """
        return self.finish(self.start(rng))

    def start(self, rng: np.random.Generator) -> list[Sheet]:
        """:meth:`render`'s sheets, their colour still being drawn (in llvmpipe's threads):
        :meth:`finish` reads it back. Do other work in between (the crops of the previous
        sheets: :class:`OnlineCrops`), but no other draw of this renderer.

        Raises:
            OnlineConfigError: the object never fits the image at the configured distances.
        """
        sheets = []
        for _ in range(self.cfg.sheets_per_render):
            for _ in range(20):
                rot = None
                if self.rests is not None:
                    rot = stable_rotations(rng, TRIES, *self.rests, self.cfg.elevation)
                R, t = sheet_poses(rng, self.cfg, self.extent, rot, symmetries=self.symmetries)
                if len(R):
                    break
            else:
                raise OnlineConfigError(
                    f"data.online.distance: the object (footprint radius {np.linalg.norm(self.extent, axis=1).max():.0f} "
                    f"mm) does not fit a {self.cfg.width}x{self.cfg.height} image at {list(self.cfg.distance)} mm")
            dis = []
            if self.d_hulls:
                zmax = transform(R, t, self.hull)[..., 2].max(-1)
                dis = distractor_poses(rng, self.cfg, _footprint(self.hull, R, t, self.K), zmax, self.d_hulls)
            sheets.append((R, t, dis))
        return self._start(rng, sheets)

    def finish(self, sheets: list[Sheet]) -> list[Sheet]:
        """The sheets of :meth:`start`, with their colour (``rgba``) read back.

        Raises:
            OnlineConfigError: the object renders nothing at the configured distances.
        """
        c = self.cfg
        if not any(sheet.rgba[..., 3].any() for sheet in self._read(sheets)):
            raise OnlineConfigError(
                f"data.online.distance: the object renders nothing at {list(c.distance)} mm "
                f"(fx {c.fx} px; the far plane is at {FAR:.0f} mm)")
        return sheets

    def _read(self, sheets: list[Sheet]) -> list[Sheet]:
        """Read back the drawn colour of :meth:`_start`'s sheets (their ``rgba``)."""
        c = self.cfg
        big = self.renderer.read()
        if c.supersample > 1:  # an integer factor: INTER_AREA is the box filter
            big = cv2.resize(big, (big.shape[1] // c.supersample, big.shape[0] // c.supersample),
                             interpolation=cv2.INTER_AREA)
        cols, _ = _grid(c.sheets_per_render)
        W, H = c.width, c.height
        for j, sheet in enumerate(sheets):
            r, q = divmod(j, cols)
            sheet.rgba = np.ascontiguousarray(big[r * H:(r + 1) * H, q * W:(q + 1) * W])
        return sheets

    def render_poses(self, rng: np.random.Generator, R: np.ndarray, t: np.ndarray,
                     distractors: list[tuple[int, np.ndarray, np.ndarray]] = ()) -> Sheet:
        """The sheet of given poses, under random materials and lights from ``rng``
        (:meth:`render_sheets` of one sheet).

        Args:
            rng: the random generator.
            R: (n, 3, 3) model-to-camera rotations.
            t: (n, 3) model-to-camera translations, mm; the footprints must not overlap.
            distractors: neighbours ``(model index, R, t)`` (:func:`distractor_poses`),
                drawn in the RGBA only; their materials are drawn from ``rng`` last.

        Returns:
            The sheet.
        """
        return self.render_sheets(rng, [(R, t, list(distractors))])[0]

    def render_sheets(self, rng: np.random.Generator, sheets: list) -> list[Sheet]:
        """Sheets of given poses in one pyrender call, under materials and lights from
        ``rng`` that they share.

        Args:
            rng: the random generator.
            sheets: at most ``sheets_per_render`` of ``(R (n, 3, 3), t (n, 3) mm,
                distractors)``: model-to-camera poses whose footprints do not overlap, and
                neighbours ``[(model index, R, t), ...]`` (:func:`distractor_poses`), drawn
                in the RGBA only; their materials are drawn from ``rng`` last.

        Returns:
            The sheets, each the camera's image of its own poses alone.
        """
        return self._read(self._start(rng, sheets))

    def _start(self, rng: np.random.Generator, sheets: list) -> list[Sheet]:
        """Draw ``sheets`` (as :meth:`render_sheets`'s) and, while llvmpipe rasterizes,
        compute their primitive labels and boxes; ``rgba`` is None until :meth:`_read`."""
        c = self.cfg
        if not 0 < len(sheets) <= c.sheets_per_render:
            raise ValueError(f"{len(sheets)} sheets for a renderer of {c.sheets_per_render}")
        self._set_scene(rng, sheets)
        self.renderer.draw(self.scene)
        out = []
        base = PRIMITIVE_ID  # the primitive boxes of the Labeler's object 0
        for R, t, dis in sheets:
            n = len(R)
            labels = np.empty((3, c.height, c.width), np.int32)
            for a in range(3):
                items = []
                for k in range(n):
                    items += [(base, R[k], t[k]), (base + 1 + a, R[k], t[k])]
                _, labels[a] = self.labeler.ren.render_instances(items, self.K)
            # the pixels whose centres (x + 0.5, y + 0.5) the projected models span
            fp = _footprint(self.hull, R, t, self.K).reshape(n, 4)
            lo, hi = np.ceil(fp[:, :2] - 0.5).astype(int), np.floor(fp[:, 2:] - 0.5).astype(int)
            boxes = np.concatenate([lo, np.maximum(hi - lo, 0)], 1)
            out.append(Sheet(R, t, self.K, None, labels, boxes, len(dis)))
        return out

    def primitive_crops(self, sheet: Sheet, k: int, box: np.ndarray, size: int) -> np.ndarray:
        """``crop_image`` of instance k's three primitive images, computed on the image
        window the box reads only.

        Args:
            sheet: the sheet.
            k: the instance.
            box: ``(u0, v0, side)`` px.
            size: crop side, px.

        Returns:
            (3, size, size, 3) uint8 crops.
        """
        H, W = sheet.prim_labels.shape[1:]
        u0, v0, side = (float(x) for x in box)
        x0, y0 = max(0, int(np.floor(u0)) - 2), max(0, int(np.floor(v0)) - 2)
        x1, y1 = min(W, int(np.ceil(u0 + side)) + 2), min(H, int(np.ceil(v0 + side)) + 2)
        if x1 <= x0 or y1 <= y0:
            return np.zeros((3, size, size, 3), np.uint8)
        sub = np.array([u0 - x0, v0 - y0, side])
        out = np.empty((3, size, size, 3), np.uint8)
        for a in range(3):
            lab = sheet.prim_labels[a, y0:y1, x0:x1]
            cube, bar = (lab == 2 * k).view(np.uint8), (lab == 2 * k + 1).view(np.uint8)  # disjoint 0/1
            im = cv2.merge([cube * P.CUBE_COLOR[c] + bar * P.COLORS[a][c] for c in range(3)])
            out[a] = crop_image(im, sub, size)
        return out

    def close(self) -> None:
        """Free the GL context (quietly at interpreter exit, when pyrender's imports fail)."""
        try:
            self.renderer.delete()
        except Exception:
            pass
        self.labeler.close()


class Backgrounds:
    """Random (S, S, 3) uint8 background patches from procedural textures and/or image files."""

    def __init__(self, use_textures: bool, files: list[Path], rng: np.random.Generator, pool: int = 32) -> None:
        self.files = files
        self.textures = []
        if use_textures:
            for _ in range(pool):
                lin = texture(rng, 128)
                self.textures.append(np.clip(255 * lin ** (1 / 2.2), 0, 255).astype(np.uint8))
        self._cache: dict[int, np.ndarray] = {}

    def _image(self, i: int) -> np.ndarray:
        if i not in self._cache:
            if len(self._cache) >= 64:
                self._cache.pop(next(iter(self._cache)))
            self._cache[i] = bop.read_rgb(self.files[i])
        return self._cache[i]

    def patch(self, rng: np.random.Generator, size: int) -> np.ndarray:
        n_tex, n_img = len(self.textures), len(self.files)
        k = int(rng.integers(n_tex + (n_tex if n_img else 0))) if n_tex else -1
        src = self.textures[k] if 0 <= k < n_tex else self._image(int(rng.integers(n_img)))
        h, w = src.shape[:2]
        side = int(rng.uniform(0.25, 1.0) * min(h, w))
        side = max(side, 8)
        y, x = int(rng.integers(0, h - side + 1)), int(rng.integers(0, w - side + 1))
        return cv2.resize(src[y:y + side, x:x + side], (size, size), interpolation=cv2.INTER_AREA)


class OnlineCrops(IterableDataset):
    """An endless stream of rendered training crops of one object; items as
    :class:`model.data.CropDataset`'s: ``crop`` (3, S, S) float32 RGB in [0, 1],
    ``primitives`` (3 axes, 3, S, S) float32 in [0, 1], ``keypoints`` (3, 14, 2) float32
    crop px, ``box`` (3,) float64 (u0, v0, side) px in the sheet (camera
    :func:`camera_matrix`), ``index`` its place in the rendered order, ``R`` (3, 3) and
    ``t`` (3,) mm the pose, ``bbox`` (4,) float64 (x, y, w, h) px the box of the projected
    model in the sheet (BOP's bbox_obj).

    The crops go out through a buffer of ``data.online.shuffle`` crops, in random order,
    unless ``shuffle`` is False (held-out sets, where the order does not matter: rendered
    order, no buffer to fill). Randomness comes from (seed, start, worker id) only;
    ``start`` (the first epoch of a run, or of its resumption) makes a resumed run see new
    samples. The renderers are made on first iteration, in the worker process.
    """

    def __init__(self, dataset: str | Path, split: str, obj_id: int, cfg: DataConfig, seed: int = 0,
                 start: int = 0, shuffle: bool = True) -> None:
        self.dataset, self.split, self.obj_id = Path(dataset), split, obj_id
        self.cfg, self.seed, self.start, self.shuffle = cfg, seed, start, shuffle
        mdir = bop.models_dir(dataset)
        info = bop.read_models_info(mdir / "models_info.json")
        if obj_id not in info:
            raise KeyError(f"{mdir / 'models_info.json'}: unknown object id {obj_id}")
        self.diameter = info[obj_id].diameter
        self.symmetries = None
        if cfg.symmetry == "canonical" and info[obj_id].is_symmetric:
            self.symmetries = symmetry_transforms(info[obj_id])[0]
        self.mesh_path = bop.model_path(mdir, obj_id)
        if not self.mesh_path.is_file():
            raise bop.FormatError(self.mesh_path, None, f"model file of object {obj_id} not found")
        self.distractors: list[Path] = []
        if cfg.online.distractors > 0:
            self.distractors = [bop.model_path(mdir, o) for o in sorted(info) if o != obj_id]
            if not self.distractors:
                raise OnlineConfigError(f"data.online.distractors: {mdir / 'models_info.json'} has no other "
                                        f"object than {obj_id}")
            for path in self.distractors:
                if not path.is_file():
                    raise bop.FormatError(path, None, "model file of a distractor not found")
        self.use_textures, self.files = background_files(cfg.online.backgrounds, self.dataset, split)
        load_augmenter(cfg.augment)  # fail here, not in a worker, on a bad augmentation config

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = get_worker_info()
        wid = 0 if info is None else info.id
        rng = np.random.default_rng([self.seed, self.start, wid, 7001])
        ren = SheetRenderer(self.mesh_path, self.diameter, self.cfg.online, self.symmetries, self.distractors)
        bgs = Backgrounds(self.use_textures, self.files, rng)
        augment = load_augmenter(self.cfg.augment)
        # the shuffle has its own generator: the crops do not depend on the buffer's size
        order = np.random.default_rng([self.seed, self.start, wid, 7002])
        size, held = self.cfg.online.shuffle if self.shuffle else 0, []
        count = 0
        try:
            pending = ren.start(rng)
            while True:
                # the next sheets are drawn (in llvmpipe's threads) while these are cropped
                sheets = ren.finish(pending)
                pending = ren.start(rng)
                for sheet in sheets:
                    for k in range(len(sheet.R)):
                        item = self._item(ren, sheet, k, rng, bgs, augment, count)
                        count += 1
                        if len(held) < size:
                            held.append(item)
                            continue
                        if size:
                            j = int(order.integers(size))
                            item, held[j] = held[j], item
                        yield item
        finally:
            ren.close()

    def _item(self, ren: SheetRenderer, sheet: Sheet, k: int, rng: np.random.Generator, bgs: Backgrounds,
              augment, count: int) -> dict[str, torch.Tensor]:
        c, S = self.cfg, self.cfg.crop_size
        box = crop_box(sheet.boxes[k], c.box_scale, rng, c.shift, c.zoom)
        rgba = crop_image(sheet.rgba, box, S).astype(np.float32)
        alpha = rgba[..., 3:] / 255.0
        bg = bgs.patch(rng, S).astype(np.float32)
        rgb = np.clip(rgba[..., :3] + (1.0 - alpha) * bg, 0, 255).round().astype(np.uint8)
        if augment is not None:
            mask = alpha[..., 0] > 0.5
            if sheet.distractors:  # neighbours outside the box (+1 px) are not the object
                x, y, w, h = sheet.boxes[k]
                (c0, r0), (c1, r1) = to_crop(np.array([[x - 1.0, y - 1.0], [x + w + 2.0, y + h + 2.0]]), box, S)
                centres = np.arange(S) + 0.5
                mask &= ((centres >= r0) & (centres < r1))[:, None] & ((centres >= c0) & (centres < c1))[None]
            rgb = augment(rgb, mask, rng)
        prims = ren.primitive_crops(sheet, k, box, S)
        kp = keypoint_targets(sheet.R[k], sheet.t[k], sheet.K, self.diameter, box, S)
        return {**crop_item(rgb, prims, kp, box, count),
                "R": torch.from_numpy(sheet.R[k]), "t": torch.from_numpy(sheet.t[k]),
                "bbox": torch.from_numpy(np.asarray(sheet.boxes[k], np.float64))}
