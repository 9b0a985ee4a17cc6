"""Depth / instance rasterizers: analytic silhouettes and depths, ROI identity, real data.

Backend-independent tests run on both the OpenGL ``Renderer`` and the numba
``CpuRenderer`` (fixture ``backend``); the GL one is benchmarks/gl_render.py. Expected
values come from ray casting through pixel centres (x + 0.5, y + 0.5; tests/raycast.py,
shared with the datagen label tests), never from a renderer itself, except where the two
backends are compared with each other, and where the CPU kernel is compared bit for bit
with the vectorized numpy rasterizer it replaced (kept at the end of this file as the
reference, ``reference_draw``).
"""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import trimesh

from benchmarks.gl_render import Renderer
from evaluation import bop
from evaluation.raster import CpuRenderer
from tests.raycast import pixel_rays, slab

W, H = 64, 48
SQUARE, BOX, APE = 1, 2, 3


def rot(axis, deg: float) -> np.ndarray:
    """Rotation matrix about ``axis`` by ``deg`` degrees (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    A = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return c * np.eye(3) + s * A + (1 - c) * np.outer(a, a)


def square(x0: float, x1: float, y0: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    """Two triangles spanning [x0, x1] x [y0, y1] at model z = 0 (mm)."""
    v = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


K0 = np.array([[100.0, 0, 32], [0, 100, 24], [0, 0, 1]])
BOX_LO, BOX_HI = np.array([-15.0, -10, -12]), np.array([15.0, 10, 12])


@pytest.fixture(scope="module", params=[Renderer, CpuRenderer], ids=["gl", "cpu"])
def backend(request):
    """The renderer class under test."""
    return request.param


@pytest.fixture(scope="module")
def renderer(backend):
    r = backend(W, H)
    r.add_model(SQUARE, *square(-21.3, 17.7, -12.9, 9.6))
    box = trimesh.creation.box(bounds=[BOX_LO, BOX_HI])
    r.add_model(BOX, box.vertices, box.faces)
    yield r
    r.close()


@pytest.fixture(scope="module")
def ape(lmo_dev):
    return bop.load_model(bop.model_path(lmo_dev / "models", 1))


def test_square_facing_camera_covers_analytic_pixel_set(renderer):
    depth = renderer.render_depth(SQUARE, np.eye(3), np.array([0.0, 0, 500]), K0)
    assert depth.shape == (H, W) and depth.dtype == np.float32
    # Pixel centre (x + 0.5, y + 0.5) back-projects at z = 500 to X = (u - cx) z / fx.
    X = (np.arange(W) + 0.5 - 32) * 500 / 100
    Y = (np.arange(H) + 0.5 - 24) * 500 / 100
    # No pixel centre within 0.1 mm (0.02 px) of an edge: the expected set is unambiguous.
    assert np.abs(X[:, None] - [-21.3, 17.7]).min() > 0.1
    assert np.abs(Y[:, None] - [-12.9, 9.6]).min() > 0.1
    inside = ((Y >= -12.9) & (Y <= 9.6))[:, None] & ((X >= -21.3) & (X <= 17.7))[None, :]
    assert inside.sum() == 8 * 5  # x in 28..35 (X = -17.5..17.5), y in 21..25 (Y = -12.5..7.5)
    assert np.array_equal(depth > 0, inside)
    np.testing.assert_allclose(depth[inside], 500.0, rtol=1e-6)


def test_tilted_plane_depth_is_exact_z_along_pixel_rays(backend):
    r = backend(160, 120)
    r.add_model(7, *square(-100, 100, -100, 100))
    K = np.array([[150.0, 0, 80], [0, 150, 60], [0, 0, 1]])
    R, t = rot([1, 0.3, 0], 50), np.array([5.0, -3, 400])
    depth = r.render_depth(7, R, t, K)
    d = pixel_rays(K, 160, 120)
    n = R[:, 2]  # plane normal in the camera frame; the plane passes through t
    z = (n @ t) / (d @ n)  # z of the ray-plane intersection (d has z = 1)
    q = (z[..., None] * d - t) @ R  # intersection in model coordinates (R^T (p - t))
    inner = (np.abs(q[..., :2]) <= 100 - 0.05).all(-1)
    outer = (np.abs(q[..., :2]) <= 100 + 0.05).all(-1)
    hit = depth > 0
    assert inner.sum() > 2000 and (inner <= hit).all() and (hit <= outer).all()
    assert (outer & ~inner).sum() < 0.1 * inner.sum()  # only rim pixels are ambiguous
    np.testing.assert_allclose(depth[hit], z[hit], rtol=1e-5)
    if backend is CpuRenderer:  # float64 plane depth, rounded once to float32
        np.testing.assert_allclose(depth[hit], z[hit], rtol=1.2e-7)
    assert np.ptp(z[hit]) > 100  # really tilted: depth spans > 10 cm
    r.close()


@pytest.mark.parametrize("K", [
    np.array([[120.0, 0, 20.3], [0, 80, 30.7], [0, 0, 1]]),  # fx != fy, off-centre
    np.array([[90.0, 14, 40.2], [0, 70, 17.9], [0, 0, 1]]),  # with skew
])
def test_box_silhouette_and_depth_any_intrinsics(renderer, K):
    R, t = rot([0.2, 1, 0.4], 35), np.array([-8.0, 6, 160])
    depth = renderer.render_depth(BOX, R, t, K)
    d = pixel_rays(K, W, H)
    _, z = slab(d, R, t, BOX_LO, BOX_HI)
    inner, _ = slab(d, R, t, BOX_LO + 0.05, BOX_HI - 0.05)
    outer, _ = slab(d, R, t, BOX_LO - 0.05, BOX_HI + 0.05)
    mask = depth > 0
    assert inner.sum() > 150 and (inner <= mask).all() and (mask <= outer).all()
    np.testing.assert_allclose(depth[inner], z[inner], rtol=1e-5)


@pytest.mark.parametrize("name, R, t", [
    ("near the right border", rot([1, 1, 0], 70), [305.0, -20, 700]),
    ("partly outside", rot([0, 1, 1], 120), [-375.0, 300, 700]),
    ("through the near plane", rot([1, 0, 0], 80), [35.0, 0, 28]),
])
def test_roi_render_equals_full_frame_bit_for_bit(backend, ape, name, R, t):
    r = backend(160, 120)
    r.add_model(APE, ape.vertices, ape.faces)
    K = np.array([[150.0, 0, 81.3], [0, 140, 58.6], [0, 0, 1]])
    full = r.render_depth(APE, R, t, K, roi=False)
    assert 0 < (full > 0).sum() < full.size, name
    assert np.array_equal(r.render_depth(APE, R, t, K), full), name
    crop, (x0, y0) = r.render_depth_roi(APE, R, t, K)
    h, w = crop.shape
    assert crop.dtype == np.float32 and h * w < full.size
    z = (ape.vertices @ R.T + t)[:, 2]
    if name == "through the near plane":  # part of the model is clipped by it
        assert z.min() < r.clip_near < z.max()
    else:
        assert z.min() > r.clip_near and h * w < full.size / 4
    assert np.array_equal(crop, full[y0:y0 + h, x0:x0 + w])
    outside = full.copy()
    outside[y0:y0 + h, x0:x0 + w] = 0
    assert not outside.any()
    r.close()


@pytest.mark.parametrize("t", [[0.0, 0, -500], [0.0, 0, -5], [5000.0, 0, 500], [0.0, 0, 20000]])
def test_invisible_object_gives_empty_image(renderer, t):
    """Behind the camera, closer than the near plane, outside the image, beyond far."""
    assert not renderer.render_depth(BOX, np.eye(3), t, K0).any()
    assert not renderer.render_depth(BOX, np.eye(3), t, K0, roi=False).any()
    crop, offset = renderer.render_depth_roi(BOX, np.eye(3), t, K0)
    assert crop.shape == (0, 0) and offset == (0, 0)
    depth, inst = renderer.render_instances([(BOX, np.eye(3), t)], K0)
    assert not depth.any() and (inst == -1).all()


def test_instances_nearer_surface_owns_overlap(renderer):
    far = (SQUARE, np.eye(3), np.array([-8.0, 0, 600]))
    near = (SQUARE, np.eye(3), np.array([10.0, 4, 500]))
    d_far, d_near = renderer.render_depth(*far, K0), renderer.render_depth(*near, K0)
    overlap = (d_far > 0) & (d_near > 0)
    assert overlap.sum() > 10 and ((d_far > 0) & ~overlap).any()
    depth, inst = renderer.render_instances([far, near], K0)
    assert depth.dtype == np.float32 and inst.dtype == np.int32
    expected = np.where((d_near > 0) & ((d_near < d_far) | (d_far == 0)), d_near, d_far)
    assert np.array_equal(depth, expected)
    assert (inst[overlap] == 1).all()
    assert np.array_equal(inst == 1, d_near > 0)
    assert np.array_equal(inst == 0, (d_far > 0) & ~(d_near > 0))
    assert np.array_equal(inst == -1, (d_far == 0) & (d_near == 0))
    full = renderer.render_instances([far, near], K0, roi=False)
    assert np.array_equal(full[0], depth) and np.array_equal(full[1], inst)



def test_instances_in_their_rectangles_are_the_full_frame_render(renderer):
    """render_instances draws only inside the objects' candidate rectangles (batched per
    hull size, one by one where a hull crosses the near plane): random scenes of several
    objects, some partly outside the image, behind the camera or cut by the near plane,
    give the full frame's depth and ownership exactly."""
    rng = np.random.default_rng(11)
    kinds = {"outside": 0, "near": 0, "behind": 0}
    for _ in range(40):
        objs = []
        for _ in range(int(rng.integers(1, 7))):
            t = np.array([*rng.uniform(-250, 250, 2), rng.uniform(-150, 900)])
            objs.append((int(rng.choice([BOX, SQUARE])), rot(rng.normal(size=3), rng.uniform(0, 180)), t))
            kinds["near"] += bool(abs(t[2] - renderer.clip_near) < 20)  # the box reaches 22 mm from its centre
            kinds["behind"] += bool(t[2] < -40)
            u, v = (K0 @ t)[:2] / t[2]
            kinds["outside"] += bool(t[2] > 100 and not (0 <= u < renderer.width and 0 <= v < renderer.height))
        got = renderer.render_instances(objs, K0)
        full = renderer.render_instances(objs, K0, roi=False)
        assert np.array_equal(got[0], full[0]) and np.array_equal(got[1], full[1])
    assert min(kinds.values()) >= 3, kinds

def test_reuse_gives_the_same_results_as_a_fresh_renderer(backend, renderer):
    rng = np.random.default_rng(3)
    poses = [
        (rot(rng.normal(size=3), rng.uniform(0, 180)), np.array([*rng.uniform(-60, 60, 2), 450]))
        for _ in range(12)
    ]
    first = [renderer.render_depth(BOX, R, t, K0) for R, t in poses]
    scene = renderer.render_instances([(BOX, R, t) for R, t in poses[:4]], K0)
    fresh = backend(W, H)  # a second context in the same thread (GL)
    box = trimesh.creation.box(bounds=[BOX_LO, BOX_HI])
    fresh.add_model(BOX, box.vertices, box.faces)
    for (R, t), d in zip(poses, first, strict=True):
        assert np.array_equal(fresh.render_depth(BOX, R, t, K0), d)
    again = fresh.render_instances([(BOX, R, t) for R, t in poses[:4]], K0)
    assert np.array_equal(again[0], scene[0]) and np.array_equal(again[1], scene[1])
    fresh.close()
    assert np.array_equal(renderer.render_depth(BOX, *poses[0], K0), first[0])


def test_survives_another_library_terminating_the_egl_display():
    """pyrender's OffscreenRenderer.delete() calls eglTerminate on the shared display."""
    from OpenGL import EGL

    renderer = Renderer(W, H)
    box = trimesh.creation.box(bounds=[BOX_LO, BOX_HI])
    renderer.add_model(BOX, box.vertices, box.faces)
    R, t = rot([1, 2, 3], 40), np.array([3.0, -2, 300])
    ref = renderer.render_depth(BOX, R, t, K0)
    other = Renderer(W, H)
    other.add_model(SQUARE, *square(-5, 5, -5, 5))
    EGL.eglTerminate(EGL.eglGetCurrentDisplay())  # destroys every context on it
    assert np.array_equal(renderer.render_depth(BOX, R, t, K0), ref)  # rebuilt, same pixels
    other.close()
    renderer.close()


def test_real_model_matches_real_depth(backend, lmo_dev, ape):
    scene = lmo_dev / "test" / "000002"
    gt = bop.read_scene_gt(scene / "scene_gt.json")[3][0]
    cam = bop.read_scene_camera(scene / "scene_camera.json")[3]
    real = bop.read_depth(bop.image_path(scene, "depth", 3), cam.depth_scale)
    assert gt.obj_id == 1 and real.shape == (480, 640)
    with backend(640, 480) as r:
        r.add_model(gt.obj_id, ape.vertices, ape.faces)
        depth = r.render_depth(gt.obj_id, gt.R, gt.t, cam.K)
        shifted = r.render_depth(gt.obj_id, gt.R, gt.t - [0, 0, 40], cam.K)

    def visible_error(d: np.ndarray) -> tuple[int, float]:
        # The ape is mostly occluded here: as BOP's mask_visib, a pixel is visible when
        # the real surface is not in front of the rendered one by more than 15 mm.
        vis = (d > 0) & (real > 0) & (d - real <= 15)
        return int(vis.sum()), float(np.median(np.abs(d - real)[vis]))

    assert (depth > 0).sum() > 500
    n, err = visible_error(depth)
    assert n > 100 and err < 10
    assert visible_error(shifted)[1] > 20  # a wrong pose fails the same check


def test_bad_input_errors(backend, renderer):
    R, t = np.eye(3), np.array([0.0, 0, 500])

    def one_line(exc_info) -> None:
        assert "\n" not in str(exc_info.value)

    with pytest.raises(KeyError, match="unknown obj_id 99") as e:
        renderer.render_depth(99, R, t, K0)
    with pytest.raises(KeyError, match="99"):
        renderer.render_instances([(SQUARE, R, t), (99, R, t)], K0)
    assert not renderer.has_model(99) and renderer.has_model(SQUARE)
    bad = [
        (lambda: renderer.render_depth(SQUARE, np.full((3, 3), np.nan), t, K0), "R contains NaN"),
        (lambda: renderer.render_depth(SQUARE, R, [0, 0, np.inf], K0), "t contains NaN or inf"),
        (lambda: renderer.render_depth(SQUARE, np.eye(4), t, K0), r"R must have shape \(3, 3\)"),
        (lambda: renderer.render_depth(SQUARE, R, [0, 0, 1, 5], K0), r"t must have shape \(3,\)"),
        (lambda: renderer.render_depth(SQUARE, R, t, K0[:2]), r"K must have shape"),
        (lambda: renderer.render_depth(SQUARE, R, t, K0 * 2), r"K must be \[\[fx"),
        (lambda: renderer.render_depth_roi(SQUARE, R, "x", K0), "t must be a numeric"),
        (lambda: renderer.render_instances([(SQUARE, R)], K0), r"objects\[0\] must be"),
        (lambda: renderer.add_model(5, np.zeros((4, 2)), [[0, 1, 2]]), "vertices must have shape"),
        (lambda: renderer.add_model(5, np.zeros((4, 3)), [[0, 1, 4]]), "faces must be integer"),
        (lambda: backend(0, 10), "width and height"),
    ]
    for call, msg in bad:
        with pytest.raises(ValueError, match=msg) as e:
            call()
        one_line(e)
    assert not renderer.has_model(5)


def test_open_box_shows_its_inside_through_the_hole(backend):
    """Both sides are drawn: through a missing face the inner side of the far face shows."""
    box = trimesh.creation.box(bounds=[BOX_LO, BOX_HI])
    faces = box.faces[box.face_normals[:, 2] > -0.5]  # drop the face nearest the camera
    t = np.array([0.0, 0, 150])
    with backend(W, H) as r:
        r.add_model(BOX, box.vertices, faces)
        depth = r.render_depth(BOX, np.eye(3), t, K0)
    far = t[2] + BOX_HI[2]
    xy = pixel_rays(K0, W, H)[..., :2] * far  # where the pixel rays meet the far face's plane
    inner = (np.abs(xy) < BOX_HI[:2] - 0.05).all(-1)  # through the hole onto the far face
    assert inner.sum() > 150
    np.testing.assert_allclose(depth[inner], far, rtol=1e-6)


# -- the CPU backend: exactness of its own rules, and agreement with OpenGL ---------------


def test_cpu_shared_edges_through_pixel_centres_cover_each_pixel_once():
    """A grid mesh with every vertex on a pixel centre: the top-left rule gives each pixel
    to exactly one triangle, and the square [2, 12] x [3, 11] covers x 2..11, y 3..10."""
    K = np.array([[64.0, 0, 0.5], [0, 64, 0.5], [0, 0, 1]])  # at z = 64: pixel centre x <-> X = x
    gx, gy = np.meshgrid(np.arange(2, 13), np.arange(3, 12))
    v = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1).astype(float)
    i = (np.arange(8)[:, None] * 11 + np.arange(10)[None]).ravel()  # cell corners i, i+1, i+11, i+12
    a, b, c, d = i, i + 1, i + 11, i + 12
    flip = (i // 11 + i % 11) % 2 == 1  # alternate the diagonal
    faces = np.concatenate([
        np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1)),
        np.where(flip[:, None], np.stack([a, d, c], 1), np.stack([b, d, c], 1)),
    ])
    expected = np.zeros((16, 16), bool)
    expected[3:11, 2:12] = True
    r = CpuRenderer(16, 16)
    t = np.array([0.0, 0, 64])
    for winding in (faces, faces[:, ::-1]):
        r.add_model(1, v, winding)
        hits = np.zeros((16, 16), np.int32)  # fragments (covering triangles) per pixel
        depth, _ = r._draw([(r._meshes[1], np.eye(3), t)], K, (0, 0, 16, 16), False, hits=hits)
        assert hits.max() == 1 and np.array_equal(hits == 1, expected)  # none covered twice
        assert np.array_equal(r.render_depth(1, np.eye(3), t, K) > 0, expected)
        assert (depth[expected] == 64).all()
        ref, _ = reference_draw(r, [(r._meshes[1], np.eye(3), t)], K, (0, 0, 16, 16), False)
        assert np.array_equal(depth, ref)


def _random_pose(rng, z: float, spread: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([*rng.uniform(-spread, spread, 2), z])
    return rot(rng.normal(size=3), rng.uniform(0, 360)), t


def test_cpu_kernel_matches_numpy_reference_bit_for_bit(lmo_dev):
    """The numba kernel gives the images of the numpy rasterizer it replaced, to the bit:
    every LM-O model at random poses (culled or not, cut by the near plane, cut by the far
    plane, partly outside the image, skewed intrinsics), full frame and ROI, and a scene
    of all of them with instances."""
    scene = lmo_dev / "test" / "000002"
    K = bop.read_scene_camera(scene / "scene_camera.json")[3].K
    K_skew = K + [[0, 9.5, 3.3], [0, 0, -2.1], [0, 0, 0]]
    gts = bop.read_scene_gt(scene / "scene_gt.json")[3]
    r, far = CpuRenderer(640, 480), CpuRenderer(640, 480, clip_near=5.0, clip_far=700.0)
    rng = np.random.default_rng(5)
    kinds = {"near": 0, "far": 0, "culled": 0, "outside": 0}
    for gt in gts:
        m = bop.load_model(bop.model_path(lmo_dev / "models", gt.obj_id))
        r.add_model(gt.obj_id, m.vertices, m.faces)
        mesh = far._meshes[gt.obj_id] = r._meshes[gt.obj_id]  # (read only: may be shared)
        calls = [(r, K, _random_pose(rng, rng.uniform(300, 1200))) for _ in range(2)]
        calls += [(r, K_skew, _random_pose(rng, rng.uniform(40, 70), spread=10)),  # near
                  (far, K, _random_pose(rng, 700.0, spread=30)),  # far plane through it
                  (r, K, _random_pose(rng, 500.0, spread=500))]  # likely partly outside
        for ren, KK, (R, t) in calls:
            z = (np.asarray(m.vertices) @ R.T + t)[:, 2]
            kinds["near"] += bool(z.min() < ren.clip_near < z.max())
            kinds["far"] += bool(z.min() < ren.clip_far < z.max())
            kinds["culled"] += mesh.cull is not None and z.min() >= ren.clip_near
            items = [(ren._meshes[gt.obj_id], R, t)]
            if z.max() > ren.clip_far:  # also the full frame
                ref, _ = reference_draw(ren, items, KK, (0, 0, 640, 480), False)
                got = ren.render_depth(gt.obj_id, R, t, KK, roi=False)
                assert got.dtype == np.float32 and np.array_equal(got, ref), gt.obj_id
            rect = ren.roi(gt.obj_id, R, t, KK)
            if rect is not None:
                crop, _ = ren.render_depth_roi(gt.obj_id, R, t, KK)
                assert np.array_equal(crop, reference_draw(ren, items, KK, rect, False)[0])
                kinds["outside"] += rect[0] == 0 or rect[1] == 0 or rect[2] == 640 or rect[3] == 480
    assert min(kinds.values()) >= 3, kinds
    objs = [(gt.obj_id, gt.R, gt.t) for gt in gts]
    depth, inst = r.render_instances(objs, K, roi=False)
    items = [(r._meshes[o], R, t) for o, R, t in objs]
    ref_d, ref_i = reference_draw(r, items, K, (0, 0, 640, 480), True)
    assert np.array_equal(depth, ref_d) and np.array_equal(inst, ref_i)
    assert len(np.unique(inst)) == len(objs) + 1
    stacked = [(o, R, t + [0, 0, 15 * i]) for i, (o, R, t) in enumerate(objs * 2)]  # overlaps
    depth, inst = r.render_instances(stacked, K, roi=False)
    items = [(r._meshes[o], R, t) for o, R, t in stacked]
    ref_d, ref_i = reference_draw(r, items, K, (0, 0, 640, 480), True)
    assert np.array_equal(depth, ref_d) and np.array_equal(inst, ref_i)


def test_cpu_renders_alike_in_parallel_threads(ape):
    """The kernel releases the GIL and keeps its scratch per thread."""
    r = CpuRenderer(160, 120)
    r.add_model(1, ape.vertices, ape.faces)
    K = np.array([[150.0, 0, 81.3], [0, 140, 58.6], [0, 0, 1]])
    rng = np.random.default_rng(2)
    poses = [_random_pose(rng, rng.uniform(150, 600), spread=20) for _ in range(16)]
    one = [r.render_depth(1, R, t, K) for R, t in poses]
    with ThreadPoolExecutor(4) as pool:
        many = list(pool.map(lambda p: r.render_depth(1, *p, K), poses * 3))
    assert all(np.array_equal(a, b) for a, b in zip(one * 3, many, strict=True))
    assert sum((d > 0).sum() for d in one) > 1000


def test_cpu_back_face_culling_changes_no_pixel(ape):
    """Culling is used only for closed, consistently wound meshes (either orientation)
    and gives the images of drawing both sides, also when the near plane cuts the mesh."""
    r = CpuRenderer(160, 120)
    r.add_model(1, ape.vertices, ape.faces)
    r.add_model(2, ape.vertices, ape.faces[:, ::-1])  # oriented inwards
    r.add_model(3, ape.vertices, ape.faces)
    r._meshes[3].cull = None  # reference: both sides drawn
    r.add_model(4, ape.vertices, ape.faces[1:])  # open: not culled
    r.add_model(5, *square(-5, 5, -5, 5))
    assert r._meshes[1].cull is not None and r._meshes[2].cull is not None
    assert r._meshes[4].cull is None and r._meshes[5].cull is None
    assert r._meshes[1].cull[:, :3].any(1).all()  # every face may be culled
    K = np.array([[150.0, 0, 81.3], [0, 140, 58.6], [0, 0, 1]])
    rng = np.random.default_rng(7)
    poses = [(rot(rng.normal(size=3), rng.uniform(0, 360)), np.array([*rng.normal(0, 15, 2), z]))
             for z in (150, 220, 400, 900)]
    poses.append((rot([1, 0, 0], 80), np.array([35.0, 0, 28])))  # through the near plane
    for R, t in poses:
        ref = r.render_depth(3, R, t, K)
        assert (ref > 0).sum() > 50
        assert np.array_equal(r.render_depth(1, R, t, K), ref)
        assert np.array_equal(r.render_depth(2, R, t, K), ref)


def test_cpu_without_pymeshlab_culls_nothing_and_renders_the_same(ape, monkeypatch):
    """The base install has no pymeshlab, so no self-intersection test: no face is culled,
    and the images are those of the culled mesh."""
    r = CpuRenderer(160, 120)
    r.add_model(1, ape.vertices, ape.faces)
    assert r._meshes[1].cull is not None and r._meshes[1].cull[:, :3].any(1).all()
    monkeypatch.setitem(sys.modules, "pymeshlab", None)  # import pymeshlab raises ImportError
    r.add_model(2, ape.vertices, ape.faces)
    cull = r._meshes[2].cull
    assert cull is None or not cull[:, :3].any()
    K = np.array([[150.0, 0, 81.3], [0, 140, 58.6], [0, 0, 1]])
    rng = np.random.default_rng(9)
    for z in (150, 300, 800):
        R, t = rot(rng.normal(size=3), rng.uniform(0, 360)), np.array([*rng.normal(0, 15, 2), z])
        ref = r.render_depth(1, R, t, K)
        assert (ref > 0).sum() > 50 and np.array_equal(r.render_depth(2, R, t, K), ref)


def test_cpu_rewinding_finds_the_flips_of_trimesh_fix_winding():
    """_winding_flips gives trimesh.repair.fix_winding's result (up to reversing a whole
    connected component) on a two-component mesh with random faces reversed."""
    from evaluation.raster import _winding_flips

    a = trimesh.creation.icosphere(subdivisions=2)
    b = trimesh.creation.box(bounds=[[2, 2, 2], [3, 4, 5]])
    mesh = trimesh.util.concatenate([a, b])
    rng = np.random.default_rng(4)
    bad = rng.random(len(mesh.faces)) < 0.3
    faces = np.where(bad[:, None], mesh.faces[:, ::-1], mesh.faces)
    broken = trimesh.Trimesh(mesh.vertices, faces, process=False)
    assert broken.is_watertight and not broken.is_winding_consistent
    flip = _winding_flips(broken)
    fixed = broken.copy()
    trimesh.repair.fix_winding(fixed)
    theirs = (fixed.faces != faces).any(1)
    assert fixed.is_winding_consistent and theirs.any()
    comp = np.arange(len(faces)) >= len(a.faces)
    for c in (comp, ~comp):
        assert np.array_equal(flip[c], theirs[c]) or np.array_equal(flip[c], ~theirs[c])
    rewound = np.where(flip[:, None], faces[:, ::-1], faces)
    ours = trimesh.Trimesh(mesh.vertices, rewound, process=False)
    assert ours.is_winding_consistent


def test_cpu_culling_on_rewound_meshes_changes_no_pixel(ape, lmo_dev):
    """A watertight mesh that is not consistently wound is re-wound for culling (its faces
    unchanged); the images equal those of drawing both sides: the ape with random faces
    reversed, and LM-O objects 5 and 10 (inconsistent in the BOP files, and passing
    through themselves: a few faces whose back can be seen from outside stay unculled)."""
    rng = np.random.default_rng(8)
    reversed_ = rng.random(len(ape.faces)) < 0.1
    meshes = {1: (ape.vertices, np.where(reversed_[:, None], ape.faces[:, ::-1], ape.faces))}
    for obj_id in (5, 10):
        m = bop.load_model(bop.model_path(lmo_dev / "models", obj_id))
        meshes[obj_id] = (m.vertices, m.faces)
    r = CpuRenderer(320, 240)
    K = np.array([[290.0, 0, 161.3], [0, 285, 118.6], [0, 0, 1]])
    for obj_id, (v, f) in meshes.items():
        tm = trimesh.Trimesh(v, f, process=True)
        assert tm.is_watertight and not tm.is_winding_consistent, obj_id
        r.add_model(obj_id, v, f)
        r.add_model(100 + obj_id, v, f)
        cull = r._meshes[obj_id].cull
        assert cull is not None, obj_id
        r._meshes[100 + obj_id].cull = None  # reference: both sides drawn
        kept = ~cull[:, :3].any(1)  # faces never culled
        if obj_id == 1:  # every face, reversed or not, gets its outward normal
            assert not kept.any()
            outward = np.cross(*(ape.vertices[ape.faces[:, i]] - ape.vertices[ape.faces[:, 0]]
                                 for i in (1, 2)))
            dot = np.einsum("ij,ij->i", cull[:, :3], outward)
            assert (dot >= 0).all() and (dot > 0).mean() > 0.99
        else:
            assert kept.sum() < 100, (obj_id, kept.sum())
        for _ in range(12):
            R, t = _random_pose(rng, rng.uniform(250, 900), spread=40)
            ref = r.render_depth(100 + obj_id, R, t, K)
            assert (ref > 0).sum() > 200
            assert np.array_equal(r.render_depth(obj_id, R, t, K), ref), obj_id
    assert (~r._meshes[10].cull[:, :3].any(1)).sum() >= 10  # its folds are left unculled


def _edge_distance(meshes, pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(p,) px distance of image points ``pts`` (p, 2) to the nearest projected triangle
    edge of any of ``meshes`` [(vertices (n, 3), faces (m, 3), R, t), ...] (in front)."""
    best = np.full(len(pts), np.inf)
    for v, f, R, t in meshes:
        p = (v @ R.T + t) @ K.T
        uv = p[:, :2] / p[:, 2:]
        a = uv[f].reshape(-1, 2)
        d = uv[np.roll(f, -1, 1)].reshape(-1, 2) - a
        dd = np.maximum((d * d).sum(1), 1e-300)
        for k, q in enumerate(pts):
            w = q - a
            lam = np.clip((w * d).sum(1) / dd, 0, 1)
            best[k] = min(best[k], np.sqrt(((w - lam[:, None] * d) ** 2).sum(1)).min())
    return best


def _assert_backends_agree(gl, cpu, meshes, K, near: float, inst_gl=None, inst_cpu=None):
    """Masks (and instances) identical and depths equal within 1e-3 relative, except at
    pixel centres within 1/256 px of a triangle edge or with a surface at the near plane.

    Mesa snaps vertices to a 1/256 px grid (up to sqrt(2)/512 = 0.0028 px off), so a pixel
    centre that close to an edge may fall on its other side in GL; 1e-3 px is too tight
    (a centre 0.0012 px from an edge differs at one of the poses below).
    """
    hit_gl, hit_cpu = gl > 0, cpu > 0
    both = hit_gl & hit_cpu
    odd = (hit_gl != hit_cpu) | (both & (np.abs(gl - cpu) > 1e-3 * cpu))
    if inst_gl is not None:
        odd |= inst_gl != inst_cpu
    z = np.minimum(np.where(hit_gl, gl, np.inf), np.where(hit_cpu, cpu, np.inf))
    ys, xs = np.nonzero(odd & (z > near * 1.001))
    assert len(xs) <= max(10, both.sum() // 500)
    if len(xs):
        assert _edge_distance(meshes, np.stack([xs, ys], 1) + 0.5, K).max() < 1 / 256
    assert both.sum() > 0.99 * hit_cpu.sum() > 0


def test_cpu_and_gl_agree_on_lmo_models(lmo_dev):
    scene = lmo_dev / "test" / "000002"
    K = bop.read_scene_camera(scene / "scene_camera.json")[3].K
    gts = bop.read_scene_gt(scene / "scene_gt.json")[3]
    gl, cpu = Renderer(640, 480), CpuRenderer(640, 480)
    rng = np.random.default_rng(11)
    meshes = {}
    for gt in gts:
        m = bop.load_model(bop.model_path(lmo_dev / "models", gt.obj_id))
        meshes[gt.obj_id] = (np.asarray(m.vertices), np.asarray(m.faces))
        for r in (gl, cpu):
            r.add_model(gt.obj_id, *meshes[gt.obj_id])
        poses = [(rot(rng.normal(size=3), rng.uniform(0, 360)),
                  np.array([*rng.uniform(-150, 150, 2), rng.uniform(400, 1500)])) for _ in range(3)]
        if gt.obj_id == 1:
            poses.append((rot([1, 0, 0], 80), np.array([35.0, 0, 28])))  # through the near plane
        for R, t in poses:
            a, off_a = gl.render_depth_roi(gt.obj_id, R, t, K)
            b, off_b = cpu.render_depth_roi(gt.obj_id, R, t, K)
            assert off_a == off_b and a.shape == b.shape and b.dtype == np.float32
            shift = np.zeros(3)
            shift[:2] = off_a  # crop pixel (x, y) is image pixel (x + x0, y + y0)
            K_crop = K - np.outer(shift, [0, 0, 1])
            _assert_backends_agree(a, b, [(*meshes[gt.obj_id], R, t)], K_crop, cpu.clip_near)
    scene_objs = [(gt.obj_id, gt.R, gt.t) for gt in gts]
    (d_gl, i_gl), (d_cpu, i_cpu) = gl.render_instances(scene_objs, K), cpu.render_instances(scene_objs, K)
    assert len(np.unique(i_cpu)) == len(gts) + 1
    _assert_backends_agree(d_gl, d_cpu, [(*meshes[o], R, t) for o, R, t in scene_objs], K,
                           cpu.clip_near, i_gl, i_cpu)
    gl.close()


# -- the numpy rasterizer CpuRenderer replaced: the reference of its kernel ---------------
#
# Same method as evaluation/raster.py, organised per pass over all faces: box codes
# (int16) per vertex, candidate (triangle, pixel) pairs from np.repeat in chunks of CHUNK,
# edge functions and depths per pair, np.minimum.at z-buffer.

EPS_PX = 1e-6  # slack (px) of the candidate boxes; the edge functions decide exactly
CHUNK = 1 << 18  # candidate (triangle, pixel) pairs evaluated at a time (beyond the first)
EDGES = ((1, 2), (2, 0), (0, 1))  # edge k runs from vertex i to j, opposite vertex k


def clip_near(f: tuple, X, Y, Z, near: float):
    """Faces ``f`` (3 x (k,) intp) crossing z = near cut to their part at z >= near.

    Returns the new vertices (3 x (3k,) camera mm, at z = near, one per crossed edge
    slot, indexed from ``len(X)``) and faces (3 x (q,) intp, q <= 2k, fan of each
    clipped polygon). A crossing point is computed from the lower vertex index, so the
    two faces of an edge get bit-identical points (no crack along it).
    """
    k, n = len(f[0]), len(X)
    idx, ok, new = [], [], []
    for i in range(3):
        a, b = f[i], f[(i + 1) % 3]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (near - Z[lo]) / (Z[hi] - Z[lo])
        new.append((X[lo] + lam * (X[hi] - X[lo]), Y[lo] + lam * (Y[hi] - Y[lo])))
        idx += [a, n + 3 * np.arange(k) + i]
        ok += [Z[a] >= near, (Z[a] - near) * (Z[b] - near) < 0]
    idx, ok = np.stack(idx, 1), np.stack(ok, 1)  # (k, 6): polygon slots in cyclic order
    poly = np.take_along_axis(idx, np.argsort(~ok, axis=1, kind="stable"), 1)
    count = ok.sum(1)
    tri, quad = count >= 3, count == 4
    faces = tuple(np.concatenate([poly[tri, a], poly[quad, b]])
                  for a, b in ((0, 0), (1, 2), (2, 3)))
    nx = np.stack([p[0] for p in new], 1).ravel()  # new vertex n + 3 row + i
    ny = np.stack([p[1] for p in new], 1).ravel()
    return (nx, ny, np.full(3 * k, near)), faces


def cover(u: list, v: list, px, py):
    """Top-left coverage of pixel centres by triangles, one (triangle, pixel) pair each.

    u, v: 3 lists of (p,) vertex coordinates in pixel-index space (centre of pixel x
    at x); px, py: (p,) pixel. Returns (sel, e): indices of the covered pairs and their
    3 edge functions (e[k], opposite vertex k: twice the signed area of the pixel centre
    and edge k), each (q,).
    """
    qx = [ui - px for ui in u]
    qy = [vi - py for vi in v]
    e = [qx[i] * qy[j] - qy[i] * qx[j] for i, j in EDGES]
    # Inside: all three of one strict sign, i.e. min x max > 0; == 0: on an edge line or
    # at a vertex, where the top-left rule decides. (A nonzero e exceeds ~1e-40 px^2, so
    # the product cannot underflow.)
    mnmx = np.minimum(np.minimum(e[0], e[1]), e[2]) * np.maximum(np.maximum(e[0], e[1]), e[2])
    sel = np.flatnonzero(mnmx > 0)
    on = np.flatnonzero(mnmx == 0)
    if len(on):
        eo = [ek[on] for ek in e]
        sg = np.sign(eo[0] + eo[1] + eo[2])  # orientation; 0: degenerate, never covers
        ok = sg != 0
        for ek, (i, j) in zip(eo, EDGES, strict=True):
            a, b = sg * (v[i][on] - v[j][on]), sg * (u[j][on] - u[i][on])  # inner normal
            ok &= (sg * ek > 0) | ((ek == 0) & ((a > 0) | ((a == 0) & (b > 0))))
        sel = np.sort(np.concatenate([sel, on[ok]]))
    return sel, [ek[sel] for ek in e]



def reference_draw(r, items: list, K: np.ndarray, rect, want_inst: bool):
    """``CpuRenderer._draw`` of the renderer ``r`` (for its clipping distances), in numpy:
    the z-buffered fragments of ``items`` inside ``rect``, (depth, inst or None) crops."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    pix, z, ids = [np.zeros(0, np.intp)], [np.zeros(0)], [np.zeros(0, np.int32)]
    for i, (mesh, R, t) in enumerate(items):
        if mesh is not None:
            p, d = reference_fragments(r, mesh, R, t, K, rect)
            pix.append(p)
            z.append(d)
            ids.append(np.full(len(p), i, np.int32))
    pix, z = np.concatenate(pix), np.concatenate(z)
    zbuf = np.full(h * w, np.inf)
    np.minimum.at(zbuf, pix, z)
    inst = None
    if want_inst:
        none = np.iinfo(np.int32).max
        win = np.flatnonzero(z == zbuf[pix])
        ibuf = np.full(h * w, none, np.int32)
        np.minimum.at(ibuf, pix[win], np.concatenate(ids)[win])
        ibuf[ibuf == none] = -1
        inst = ibuf.reshape(h, w)
    zbuf[zbuf == np.inf] = 0
    return zbuf.astype(np.float32).reshape(h, w), inst


def reference_fragments(ren, m, R, t, K, rect) -> tuple[np.ndarray, np.ndarray]:
    """Covered pixels of mesh ``m`` in ``rect``: flat crop indices (q,) and z (q,) mm.

    A pixel gets one fragment per covering triangle (the z-buffer keeps the nearest).
    """
    near, far = ren.clip_near, ren.clip_far
    rx0, ry0, rx1, ry1 = rect
    # np.einsum("ij,jn->in", R, m.vt) formerly: the same sums in the same order, without
    # relying on einsum's inner loops (no FMA on x86-64 builds, but maybe elsewhere).
    P = R[:, 0:1] * m.vt[0] + R[:, 1:2] * m.vt[1] + R[:, 2:3] * m.vt[2]
    X, Y, Z = P[0] + t[0], P[1] + t[1], P[2] + t[2]  # (n,) camera frame, mm
    f = tuple(m.faces[:, i].astype(np.intp) for i in range(3))
    zlo, zhi = Z.min(), Z.max()
    if m.cull is not None and zlo >= near:
        # Cull clear back faces: the camera centre c (model frame) lies on the inner
        # side of the face plane, n . (c - V0) < 0. Exact for a closed mesh seen from
        # outside with nothing near-clipped (sidedness survives any affine x -> Rx + t).
        try:
            c = np.linalg.solve(R, -t)
        except np.linalg.LinAlgError:
            c = None
        if c is not None:
            nx, ny, nz, offsets, slack = m.cull.T
            side = offsets - (nx * c[0] + ny * c[1] + nz * c[2])
            keep = np.flatnonzero(side <= slack * (m.radius + np.linalg.norm(c)))
            f = tuple(fi[keep] for fi in f)
    if zlo < near or zhi > far:  # drop faces wholly clipped, cut those crossing near
        zf = [Z[fi] for fi in f]
        zmn = np.minimum(np.minimum(zf[0], zf[1]), zf[2])
        zmx = np.maximum(np.maximum(zf[0], zf[1]), zf[2])
        whole = np.flatnonzero((zmn >= near) & (zmn <= far))
        cut = np.flatnonzero((zmn < near) & (zmx >= near))
        f, fcut = tuple(fi[whole] for fi in f), tuple(fi[cut] for fi in f)
        if len(cut):
            new, fc = clip_near(fcut, X, Y, Z, near)
            X, Y, Z = (np.concatenate([a, b]) for a, b in zip((X, Y, Z), new, strict=True))
            f = tuple(np.concatenate([a, b]) for a, b in zip(f, fc, strict=True))
    (fx, s, cx), (_, fy, cy) = K[0], K[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = 1.0 / Z
        U = (fx * X + s * Y) * iz + (cx - 0.5)  # pixel-index space: centre of x at x
        V = fy * Y * iz + (cy - 0.5)
        # Per vertex (ceil(U - eps), -floor(U + eps), same for V) clipped to rect, as
        # int16; a face's minimum over its vertices is its box (xs, -xe, ys, -ye).
        code = np.empty((len(U), 4), np.int16)
        for col, (w, sg, lo, hi) in enumerate(
            ((U, 1, rx0, rx1), (U, -1, rx0 - 1, rx1 - 1),
             (V, 1, ry0, ry1), (V, -1, ry0 - 1, ry1 - 1))
        ):
            r = np.ceil(w - EPS_PX) if sg > 0 else np.floor(w + EPS_PX)
            code[:, col] = np.clip(r, lo, hi, out=r) * sg
    c64 = code.view(np.int64).ravel()
    box = np.minimum(np.minimum(c64[f[0]].view(np.int16), c64[f[1]].view(np.int16)),
                     c64[f[2]].view(np.int16)).reshape(-1, 4)
    cand = np.flatnonzero(np.maximum(box[:, 0] + box[:, 1], box[:, 2] + box[:, 3]) <= 0)
    if not len(cand):
        return np.zeros(0, np.intp), np.zeros(0)
    box = box.view(np.int64).ravel()[cand].view(np.int16).reshape(-1, 4)
    xs, ys = box[:, 0].astype(np.float64), box[:, 2].astype(np.float64)
    wx = 1 - box[:, 1] - xs
    cnt = (wx * (1 - box[:, 3] - ys)).astype(np.intp)
    g = [fi[cand] for fi in f]
    u, v = [U[gi] for gi in g], [V[gi] for gi in g]

    def batches():
        """(candidate index, px, py) of the pairs: each candidate at its first box
        pixel, then the other pixels of multi-pixel boxes, in chunks of CHUNK."""
        yield np.arange(len(cand)), xs, ys
        multi = np.flatnonzero(cnt > 1)
        if len(multi):
            extra = cnt[multi] - 1
            ends = np.cumsum(extra)
            for a in range(0, int(ends[-1]), CHUNK):
                gi = np.arange(a, min(a + CHUNK, int(ends[-1])))
                if len(gi) == ends[-1]:  # one chunk (the usual case): no search
                    j = np.repeat(np.arange(len(multi)), extra)
                else:
                    j = np.searchsorted(ends, gi, side="right")
                tri = multi[j]
                loc = gi - (ends[j] - extra[j]) + 1  # 1 .. cnt - 1 within the box
                wt = wx[tri].astype(np.intp)
                yield tri, xs[tri] + loc % wt, ys[tri] + loc // wt

    out_pix, out_z = [], []
    for i, (tri, px, py) in enumerate(batches()):
        sel, e = (cover(u, v, px, py) if i == 0 else
                  cover([a[tri] for a in u], [a[tri] for a in v], px, py))
        ci = tri[sel]
        izs = [iz[gi[ci]] for gi in g]
        z = (e[0] + e[1] + e[2]) / (e[0] * izs[0] + e[1] * izs[1] + e[2] * izs[2])
        pix = (py[sel] - ry0) * (rx1 - rx0) + (px[sel] - rx0)
        if zhi > far:
            ok = np.flatnonzero(z <= far)
            pix, z = pix[ok], z[ok]
        out_pix.append(pix.astype(np.intp))
        out_z.append(z)
    return np.concatenate(out_pix), np.concatenate(out_z)
