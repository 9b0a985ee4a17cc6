"""Exact depth and instance-mask rasterizer on a headless OpenGL context (EGL).

The reference GPU path of the benchmarks (``render_speed.py``, ``bop19_speed.py``) and of
the backend-parametrized tests (tests/evaluation/test_render.py); the toolkit itself
renders with the CPU rasterizer :class:`evaluation.raster.CpuRenderer`, which has the same
API and pixels. Import it as ``benchmarks.gl_render`` with the repository root on
``sys.path``.

One :class:`Renderer` holds one EGL context, one off-screen framebuffer of a fixed
size and the meshes uploaded once by object id; every call reuses them.

Conventions (bop_toolkit's, which make VSD match the official toolkit):

- Units: mm for vertices, translations and depth; px for image coordinates.
- Camera: OpenCV pinhole, x right, y down, z forward; x_c = R x_m + t; ``K`` is
  ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` (fx != fy, any cx, cy and skew s).
- Pixel (x, y) (column, row from the top-left) samples the ray through the image
  point (x + 0.5, y + 0.5), i.e. u = fx X/Z + s Y/Z + cx = x + 0.5.
- Depth is the camera-space z (not the ray length), interpolated perspective-
  correctly by the GPU and written as float32 to an R32F colour attachment of a
  framebuffer without multisampling; it is not read back from the depth buffer.
  0 means no surface. Surfaces closer than ``clip_near`` or farther than
  ``clip_far`` are clipped (bop_toolkit clips at 100 and 10000 mm; pass
  ``clip_near=100`` to reproduce its near clipping). Float32 interpolation leaves a
  relative error of about 1e-7 (a plane at 500 mm reads 499.99997).
- Both faces of every triangle are drawn (no culling); the nearest surface wins.

Route: raw OpenGL 3.3 core through PyOpenGL on a surfaceless EGL context (device
platform), one GLSL program, a framebuffer with R32F (z), R32I (instance index) and
DEPTH_COMPONENT32F attachments, ``glReadPixels`` and a flip of the rows (OpenGL's
origin is bottom-left).

Speed: each call renders only the image rectangle that can contain the object(s)
(the projected convex hull of the model, clipped conservatively at the near plane),
by a scissor over the same viewport and projection, so the pixels are bit-identical
to a full-frame render; clearing and read-back are limited to that rectangle too.
On Mesa llvmpipe (2 cores) per-triangle set-up dominates: LM-O obj_000001 (11678
faces) at 640x480 takes ~3.8 ms full-frame and ~3.4 ms as ROI
(``benchmarks/render_speed.py``). The saving should grow where clear, fragment and
read-back work weigh more (larger images, GPUs); that was not measured here.

The checks, rectangles and public render calls are shared with the numpy backend
:class:`evaluation.raster.CpuRenderer` (same API and pixels, via ``RendererBase``), which
is several times faster than llvmpipe for models of many sub-pixel triangles.

Create renderers after forking (one per process or thread); a context is not shared.
If another library terminates the shared EGL display (pyrender's
``OffscreenRenderer.delete()`` does), the next call rebuilds the context and meshes.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

try:
    import OpenGL  # noqa: E402, F401
except ImportError:  # the base install: evaluation rasterizes on the CPU (evaluation.raster)
    raise ImportError("benchmarks/gl_render.py needs PyOpenGL (it comes with pyrender: pip "
                      "install 'prima6d[model]'); evaluation itself uses the CPU rasterizer, "
                      "evaluation.raster") from None
from OpenGL import EGL as egl  # noqa: E402
from OpenGL import GL as gl  # noqa: E402
from OpenGL import platform as gl_platform  # noqa: E402
from OpenGL._opaque import opaque_pointer_cls  # noqa: E402
from OpenGL.error import GLError  # noqa: E402

from evaluation.raster import Rect, RendererBase, check_mesh, mesh_bounds  # noqa: E402

__all__ = ["Rect", "Renderer"]

_VERTEX_SHADER = """
#version 330 core
layout(location = 0) in vec3 pos;
uniform mat4 mvp;   // projection * [R | t], model (mm) to clip space
uniform vec4 zrow;  // third row of [R | t]: camera-space z of a model point
out float z;
void main() {
    z = dot(zrow, vec4(pos, 1.0));
    gl_Position = mvp * vec4(pos, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330 core
in float z;  // perspective-correct interpolation (the default 'smooth')
uniform int inst;
layout(location = 0) out float depth;
layout(location = 1) out int label;
void main() {
    depth = z;
    label = inst;
}
"""

_EGL_PLATFORM_DEVICE_EXT = 0x313F
_EGL_PLATFORM_SURFACELESS_MESA = 0x31DD


@dataclass
class _Mesh:
    vertices: np.ndarray  # (n, 3) float32 mm, kept to rebuild a lost context
    faces: np.ndarray  # (m, 3) uint32
    hull: np.ndarray  # (k, 3) float64 mm: convex-hull vertices (tight image bbox)
    corners: np.ndarray  # (8, 3) float64 mm: bounding-box corners (near-plane clipping)
    vao: int = 0
    vbo: int = 0
    ebo: int = 0


def _egl_func(name: str, restype, *argtypes):
    addr = egl.eglGetProcAddress(name)
    if not addr:
        return None
    return ctypes.CFUNCTYPE(restype, *argtypes)(addr)


def _egl_display():
    """An initialized headless EGL display: the first EGL device, else Mesa surfaceless."""
    get_display = _egl_func(
        "eglGetPlatformDisplayEXT", egl.EGLDisplay, egl.EGLenum, ctypes.c_void_p,
        ctypes.POINTER(egl.EGLint),
    )
    device_t = opaque_pointer_cls("EGLDeviceEXT")
    query = _egl_func(
        "eglQueryDevicesEXT", egl.EGLBoolean, egl.EGLint, ctypes.POINTER(device_t),
        ctypes.POINTER(egl.EGLint),
    )
    candidates = []
    if get_display is not None and query is not None:
        n = egl.EGLint()
        if query(0, None, ctypes.byref(n)) and n.value > 0:
            devices = (device_t * n.value)()
            if query(n.value, devices, ctypes.byref(n)):
                candidates += [(_EGL_PLATFORM_DEVICE_EXT, devices[i]) for i in range(n.value)]
    if get_display is not None:
        candidates.append((_EGL_PLATFORM_SURFACELESS_MESA, None))
    for platform, native in candidates:
        dpy = get_display(platform, native, None)
        if not dpy:
            continue
        try:
            if egl.eglInitialize(dpy, ctypes.pointer(egl.EGLint()), ctypes.pointer(egl.EGLint())):
                return dpy
        except Exception:  # PyOpenGL raises on EGL_FALSE; try the next candidate
            continue
    raise RuntimeError("no headless EGL display (need Mesa EGL or an EGL GPU driver)")


def _compile(vs: str, fs: str) -> int:
    prog = gl.glCreateProgram()
    shaders = []
    for src, kind in ((vs, gl.GL_VERTEX_SHADER), (fs, gl.GL_FRAGMENT_SHADER)):
        sh = gl.glCreateShader(kind)
        gl.glShaderSource(sh, src)
        gl.glCompileShader(sh)
        if not gl.glGetShaderiv(sh, gl.GL_COMPILE_STATUS):
            raise RuntimeError(f"shader compilation failed: {gl.glGetShaderInfoLog(sh)!r}")
        gl.glAttachShader(prog, sh)
        shaders.append(sh)
    gl.glLinkProgram(prog)
    if not gl.glGetProgramiv(prog, gl.GL_LINK_STATUS):
        raise RuntimeError(f"shader link failed: {gl.glGetProgramInfoLog(prog)!r}")
    for sh in shaders:
        gl.glDeleteShader(sh)
    return prog


class Renderer(RendererBase):
    """Headless depth / instance rasterizer of a fixed image size, reused across calls.

    width, height: image size in px. clip_near, clip_far: clipping distances along z
    (mm). Not thread-safe; one renderer per thread (its context is made current on
    each call, so several renderers and other GL users can share a thread).
    """

    def __init__(self, width: int, height: int, clip_near: float = 10.0, clip_far: float = 10000.0):
        super().__init__(width, height, clip_near, clip_far)
        self._ctx = None
        if type(gl_platform.PLATFORM).__name__ != "EGLPlatform":
            raise RuntimeError(
                "PyOpenGL was loaded without EGL: "
                "set PYOPENGL_PLATFORM=egl before OpenGL is imported"
            )
        self._init_gl()

    # -- context -------------------------------------------------------------------

    def _init_gl(self) -> None:
        """Create the context, program and framebuffer; re-upload any known meshes."""
        self._dpy = _egl_display()
        if not egl.eglBindAPI(egl.EGL_OPENGL_API):
            raise RuntimeError("EGL cannot bind the OpenGL API")
        attrs = (egl.EGLint * 3)(egl.EGL_RENDERABLE_TYPE, egl.EGL_OPENGL_BIT, egl.EGL_NONE)
        configs, n = (egl.EGLConfig * 1)(), egl.EGLint()
        egl.eglChooseConfig(self._dpy, attrs, configs, 1, ctypes.byref(n))
        config = configs[0] if n.value > 0 else egl.EGLConfig()  # EGL_NO_CONFIG_KHR
        ctx_attrs = (egl.EGLint * 7)(
            egl.EGL_CONTEXT_MAJOR_VERSION, 3, egl.EGL_CONTEXT_MINOR_VERSION, 3,
            egl.EGL_CONTEXT_OPENGL_PROFILE_MASK, egl.EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
            egl.EGL_NONE,
        )
        self._ctx = egl.eglCreateContext(self._dpy, config, egl.EGL_NO_CONTEXT, ctx_attrs)
        if not self._ctx:
            raise RuntimeError("EGL could not create an OpenGL 3.3 core context")
        if not egl.eglMakeCurrent(self._dpy, egl.EGL_NO_SURFACE, egl.EGL_NO_SURFACE, self._ctx):
            raise RuntimeError("eglMakeCurrent failed")
        max_size = int(gl.glGetIntegerv(gl.GL_MAX_RENDERBUFFER_SIZE))
        if max(self.width, self.height) > max_size:
            size = f"{self.width}x{self.height}"
            raise ValueError(f"image size {size} exceeds the GL limit {max_size}")
        self._prog = _compile(_VERTEX_SHADER, _FRAGMENT_SHADER)
        self._loc = {n: gl.glGetUniformLocation(self._prog, n) for n in ("mvp", "zrow", "inst")}
        self._fbo = gl.glGenFramebuffers(1)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self._fbo)
        self._rbos = list(gl.glGenRenderbuffers(3))
        for rbo, fmt, att in zip(
            self._rbos,
            (gl.GL_R32F, gl.GL_R32I, gl.GL_DEPTH_COMPONENT32F),
            (gl.GL_COLOR_ATTACHMENT0, gl.GL_COLOR_ATTACHMENT1, gl.GL_DEPTH_ATTACHMENT),
            strict=True,
        ):
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rbo)
            gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, fmt, self.width, self.height)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, att, gl.GL_RENDERBUFFER, rbo)
        gl.glDrawBuffers(2, [gl.GL_COLOR_ATTACHMENT0, gl.GL_COLOR_ATTACHMENT1])
        status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
        if status != gl.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"incomplete framebuffer (status 0x{int(status):x})")
        gl.glViewport(0, 0, self.width, self.height)
        gl.glEnable(gl.GL_DEPTH_TEST)
        gl.glDepthFunc(gl.GL_LESS)
        gl.glDisable(gl.GL_CULL_FACE)  # both sides, as bop_toolkit (models need not be closed)
        gl.glDisable(gl.GL_BLEND)
        gl.glDisable(gl.GL_DITHER)
        gl.glEnable(gl.GL_SCISSOR_TEST)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 4)
        for mesh in self._meshes.values():
            self._upload(mesh)

    def _make_current(self) -> None:
        if self._ctx is None:
            raise RuntimeError("the renderer is closed")
        if egl.eglGetCurrentContext() == self._ctx:
            return
        try:
            ok = egl.eglMakeCurrent(self._dpy, egl.EGL_NO_SURFACE, egl.EGL_NO_SURFACE, self._ctx)
        except GLError:
            ok = False
        if not ok:
            # Another library terminated the shared EGL display (pyrender's
            # OffscreenRenderer.delete() does), which destroys our context: rebuild it.
            self._init_gl()

    def close(self) -> None:
        """Free the meshes, the framebuffer and the context (idempotent)."""
        if self._ctx is None:
            return
        none = egl.EGL_NO_SURFACE
        try:
            if egl.eglGetCurrentContext() == self._ctx or egl.eglMakeCurrent(
                self._dpy, none, none, self._ctx
            ):
                for m in self._meshes.values():
                    gl.glDeleteVertexArrays(1, [m.vao])
                    gl.glDeleteBuffers(2, [m.vbo, m.ebo])
                gl.glDeleteFramebuffers(1, [self._fbo])
                gl.glDeleteRenderbuffers(3, self._rbos)
                gl.glDeleteProgram(self._prog)
                egl.eglMakeCurrent(self._dpy, none, none, egl.EGL_NO_CONTEXT)
                egl.eglDestroyContext(self._dpy, self._ctx)  # the display stays: others use it
        except GLError:
            pass  # the display was terminated elsewhere: its contexts are gone already
        finally:
            self._ctx = None
            self._meshes.clear()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # -- models --------------------------------------------------------------------

    def add_model(self, obj_id: int, vertices: np.ndarray, faces: np.ndarray) -> None:
        """Upload a triangle mesh under ``obj_id`` (replaces an existing one).

        vertices: (n, 3) model coordinates in mm; faces: (m, 3) vertex indices.
        """
        v, f = check_mesh(vertices, faces)
        hull, corners = mesh_bounds(v)
        self._make_current()
        old = self._meshes.get(obj_id)
        v32, f32 = np.ascontiguousarray(v, np.float32), np.ascontiguousarray(f, np.uint32)
        mesh = _Mesh(v32, f32, hull, corners)
        self._upload(mesh)
        self._meshes[obj_id] = mesh
        if old is not None:
            gl.glDeleteVertexArrays(1, [old.vao])
            gl.glDeleteBuffers(2, [old.vbo, old.ebo])

    @staticmethod
    def _upload(mesh: _Mesh) -> None:
        """Create the GL buffers of ``mesh`` in the current context."""
        mesh.vao = int(gl.glGenVertexArrays(1))
        gl.glBindVertexArray(mesh.vao)
        mesh.vbo, mesh.ebo = (int(b) for b in gl.glGenBuffers(2))
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, mesh.vbo)
        gl.glBufferData(gl.GL_ARRAY_BUFFER, mesh.vertices.nbytes, mesh.vertices, gl.GL_STATIC_DRAW)
        gl.glBindBuffer(gl.GL_ELEMENT_ARRAY_BUFFER, mesh.ebo)
        gl.glBufferData(
            gl.GL_ELEMENT_ARRAY_BUFFER, mesh.faces.nbytes, mesh.faces, gl.GL_STATIC_DRAW
        )
        gl.glEnableVertexAttribArray(0)
        gl.glVertexAttribPointer(0, 3, gl.GL_FLOAT, gl.GL_FALSE, 12, ctypes.c_void_p(0))
        gl.glBindVertexArray(0)

    # -- checks and geometry -------------------------------------------------------

    def _projection(self, K: np.ndarray) -> np.ndarray:
        """(4, 4) OpenCV camera (mm) to OpenGL clip space, window x = u, y = H - v."""
        W, H, n, f = self.width, self.height, self.clip_near, self.clip_far
        (fx, s, cx), (_, fy, cy) = K[0], K[1]
        return np.array([
            [2 * fx / W, 2 * s / W, 2 * cx / W - 1, 0],
            [0, -2 * fy / H, 1 - 2 * cy / H, 0],
            [0, 0, (f + n) / (f - n), -2 * f * n / (f - n)],
            [0, 0, 1, 0],
        ])

    # -- rendering -----------------------------------------------------------------

    def _draw(self, items: list, K: np.ndarray, rect: Rect, want_inst: bool):
        """Render ``items`` inside ``rect``; (depth, inst or None) crops as flipped views."""
        x0, y0, x1, y1 = rect
        w, h = x1 - x0, y1 - y0
        gl_y0 = self.height - y1  # OpenGL rows count from the bottom
        self._make_current()
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self._fbo)
        gl.glScissor(x0, gl_y0, w, h)
        gl.glClearBufferfv(gl.GL_COLOR, 0, (gl.GLfloat * 4)(0, 0, 0, 0))
        gl.glClearBufferiv(gl.GL_COLOR, 1, (gl.GLint * 4)(-1, -1, -1, -1))
        gl.glClearBufferfv(gl.GL_DEPTH, 0, (gl.GLfloat * 1)(1.0))
        gl.glUseProgram(self._prog)
        P = self._projection(K)
        for i, (mesh, R, t) in enumerate(items):
            if mesh is None:
                continue
            Rt = np.hstack([R, t[:, None]])
            mvp = P @ np.vstack([Rt, [0, 0, 0, 1]])
            gl.glUniformMatrix4fv(self._loc["mvp"], 1, gl.GL_TRUE, mvp.astype(np.float32))
            gl.glUniform4fv(self._loc["zrow"], 1, Rt[2].astype(np.float32))
            gl.glUniform1i(self._loc["inst"], i)
            gl.glBindVertexArray(mesh.vao)
            gl.glDrawElements(
                gl.GL_TRIANGLES, mesh.faces.size, gl.GL_UNSIGNED_INT, ctypes.c_void_p(0)
            )
        gl.glBindVertexArray(0)
        depth = np.empty((h, w), np.float32)
        gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
        gl.glReadPixels(x0, gl_y0, w, h, gl.GL_RED, gl.GL_FLOAT, depth.ctypes.data)
        inst = None
        if want_inst:
            inst = np.empty((h, w), np.int32)
            gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT1)
            gl.glReadPixels(x0, gl_y0, w, h, gl.GL_RED_INTEGER, gl.GL_INT, inst.ctypes.data)
            inst = inst[::-1]
        return depth[::-1], inst
