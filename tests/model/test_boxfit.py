"""Translation from the detection's box (model/boxfit.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from evaluation.bop import load_model
from evaluation.raster import CpuRenderer
from model.boxfit import box_edges, box_translation, refine_with_box

K = np.array([[572.4, 0.0, 325.3], [0.0, 573.6, 242.0], [0.0, 0.0, 1.0]])
SIZE = (640, 480)
CUBE = np.array(list(itertools.product((-40.0, 40.0), repeat=3)))


def _continuous_box(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[float, float, float, float]:
    """The pinhole extent of the points, as a BOP box whose edges are exact (w = extent - 1)."""
    X = points @ R.T + t
    u = K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2]
    v = K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]
    return (u.min(), v.min(), u.max() - u.min() - 1.0, v.max() - v.min() - 1.0)


def test_box_edges_follow_the_bop_pixel_convention():
    # pixels 10..19 set: w = 19 - 10 = 9, and they cover [10, 20]
    assert box_edges((10, 5, 9, 3)).tolist() == [10.0, 5.0, 20.0, 9.0]


@pytest.mark.parametrize("start", [(0.0, 0.0, 1.25), (15.0, -10.0, 0.8)])
def test_exact_edges_give_the_translation(start):
    R = Rotation.from_euler("xyz", [25, -35, 60], degrees=True).as_matrix()
    t = np.array([30.0, -20.0, 700.0])
    box = _continuous_box(CUBE, R, t)
    t0 = np.array([t[0] + start[0], t[1] + start[1], t[2] * start[2]])
    got = box_translation(R, t0, CUBE, K, box, SIZE)
    np.testing.assert_allclose(got, t, atol=1e-6)


def test_an_edge_on_the_image_border_is_not_used():
    R = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    t = np.array([-330.0, 0.0, 700.0])  # the cube runs off the left border
    x, y, w, h = _continuous_box(CUBE, R, t)
    assert x < 0
    clipped = (0.0, y, x + w, h)  # the visible box ends at the border; right edge unchanged
    got = box_translation(R, t * [1, 1, 1.2], CUBE, K, clipped, SIZE)
    np.testing.assert_allclose(got, t, atol=1e-6)


def test_fewer_than_three_edges_inside_give_none():
    R, t = np.eye(3), np.array([0.0, 0.0, 100.0])  # the cube fills the image
    assert box_translation(R, t, CUBE, K, (0, 0, SIZE[0] - 1, SIZE[1] - 1), SIZE) is None


def test_a_rendered_silhouette_gives_its_depth_to_within_the_pixel_rounding(builtin_set):
    """The box of a rasterized mask (BOP's integer box) has each edge within half a pixel of
    the silhouette's extent, so the depth is within ~1 px of the box's width (relative)."""
    mesh = load_model(builtin_set.model_path(10))
    r = CpuRenderer(*SIZE)
    r.add_model(10, mesh.vertices, mesh.faces)
    hull = np.asarray(mesh.convex_hull.vertices)
    for angles, t in (([30, -20, 50], [20.0, -10.0, 600.0]), ([-60, 10, 120], [-40.0, 30.0, 450.0])):
        R = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
        t = np.array(t)
        ys, xs = np.nonzero(r.render_depth(10, R, t, K) > 0)
        box = (xs.min(), ys.min(), xs.max() - xs.min(), ys.max() - ys.min())
        got = box_translation(R, t * [1.0, 1.0, 1.3], hull, K, box, SIZE)
        side = min(box[2], box[3]) + 1
        assert abs(got[2] - t[2]) < t[2] / side
        lateral = np.linalg.norm(got[:2] / got[2] - t[:2] / t[2]) * K[0, 0]  # px
        assert lateral < 1.0


def test_the_joint_fit_returns_the_pose_that_explains_keypoints_and_box():
    """Keypoints and box edges both exact: the pose that zeroes every residual is the GT one,
    found from a start 5 deg and 15 % of depth away."""
    R = Rotation.from_euler("xyz", [25, -35, 60], degrees=True).as_matrix()
    t = np.array([30.0, -20.0, 700.0])
    pts_3d = CUBE[:7] * 0.5
    X = pts_3d @ R.T + t
    pts_2d = np.stack([K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2], K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]], axis=1)
    R0 = Rotation.from_rotvec(np.radians(5.0) * np.array([0.6, 0.8, 0.0])).as_matrix() @ R
    got = refine_with_box(R0, t * [1, 1, 1.15], pts_2d, pts_3d, K, CUBE, _continuous_box(CUBE, R, t), SIZE)
    assert got is not None
    np.testing.assert_allclose(got[0], R, atol=1e-6)
    np.testing.assert_allclose(got[1], t, atol=1e-4)
    assert refine_with_box(R, t, pts_2d, pts_3d, K, CUBE, (0, 0, SIZE[0] - 1, SIZE[1] - 1), SIZE) is None
