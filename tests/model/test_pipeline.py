"""Inference steps with known inputs: Algorithm 1 + PnP from exact keypoints give the GT
pose; ICP on rendered depth improves a noisy PnP pose."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from evaluation.bop import load_model
from evaluation.errors import project, transform
from evaluation.geometry.primitive import keypoints_3d
from evaluation.raster import CpuRenderer
from model.icp import ModelSurface
from model.predict import Detection, PoseNet, Prediction, estimate

K = np.array([[572.4, 0.0, 325.3], [0.0, 573.6, 242.0], [0.0, 0.0, 1.0]])
R_GT = Rotation.from_euler("xyz", [40, 10, -70], degrees=True).as_matrix()
T_GT = np.array([-15.0, 25.0, 650.0])


@pytest.fixture(scope="module")
def scene(builtin_set):
    mesh = load_model(builtin_set.model_path(10))
    r = CpuRenderer(640, 480)
    r.add_model(10, mesh.vertices, mesh.faces)
    depth = r.render_depth(10, R_GT, T_GT, K)
    diameter = builtin_set.infos[10].diameter
    pn = PoseNet(net=None, obj_id=10, diameter=diameter, crop_size=64, box_scale=1.2,
                 surface=ModelSurface.from_mesh(mesh))
    return pn, depth


def _pred(pn: PoseNet, depth: np.ndarray, sigma, noise_px: float = 0.0, seed: int = 0) -> Prediction:
    kp = project(transform(R_GT, T_GT, keypoints_3d(pn.diameter).reshape(-1, 3)), K).reshape(3, 14, 2)
    kp = kp + np.random.default_rng(seed).normal(0, noise_px, kp.shape) if noise_px else kp
    det = Detection(10, (0.0, 0.0, 1.0, 1.0), depth > 0)
    return Prediction(det, kp, np.asarray(sigma, float))


@pytest.mark.parametrize("sigma", [(0.1, 0.1, 0.1), (0.1, 0.9, 0.9), (0.9, 0.2, 0.3)])
def test_exact_keypoints_give_the_gt_pose(scene, sigma):
    pn, depth = scene
    R, t, norm, refined = estimate(_pred(pn, depth, sigma), pn, K, sigma_o=0.4)
    assert not refined
    assert np.linalg.norm(t - T_GT) < 0.01 and np.abs(R - R_GT).max() < 1e-5
    s = np.array(sigma)
    assert norm == pytest.approx(np.linalg.norm(s[s < 0.4]))


def test_no_valid_axis_gives_no_estimate(scene):
    pn, depth = scene
    assert estimate(_pred(pn, depth, (0.5, 0.6, 0.7)), pn, K, sigma_o=0.4) is None


def test_icp_refines_a_noisy_pnp_pose_on_depth(scene):
    pn, depth = scene
    p = _pred(pn, depth, (0.1, 0.1, 0.1), noise_px=2.0, seed=3)
    _, t0, _, refined0 = estimate(p, pn, K, 0.4)
    _, t1, _, refined1 = estimate(p, pn, K, 0.4, depth=depth, sigma_icp=0.4)
    assert not refined0 and refined1
    e0, e1 = np.linalg.norm(t0 - T_GT), np.linalg.norm(t1 - T_GT)
    assert e0 > 2.0  # 2 px of noise leaves PnP millimetres off in depth
    assert e1 < 0.5 and e1 < e0 / 4
    # ICP only when the uncertainty is low enough
    _, _, _, gated = estimate(p, pn, K, 0.4, depth=depth, sigma_icp=0.1)
    assert not gated



def _boxed(pn: PoseNet, builtin_set) -> PoseNet:
    hull = np.asarray(load_model(builtin_set.model_path(10)).convex_hull.vertices)
    return PoseNet(pn.net, pn.obj_id, pn.diameter, pn.crop_size, pn.box_scale, hull=hull)


def _mask_box(depth: np.ndarray) -> tuple[float, float, float, float]:
    ys, xs = np.nonzero(depth > 0)  # BOP: w = x_max - x_min
    return (float(xs.min()), float(ys.min()), float(xs.max() - xs.min()), float(ys.max() - ys.min()))


def test_the_box_fit_keeps_an_exact_pose(scene, builtin_set):
    """Exact keypoints and the rendered silhouette's box: the pose stays the GT one to within
    the box's pixel rounding. Each edge is within half a pixel of the silhouette's: in depth
    that is ~1 px of the box's width; in rotation, half a pixel at the box's ~40 px radius
    is ~0.7 deg, so twice that bounds it."""
    pn, depth = scene
    p = _pred(pn, depth, (0.1, 0.1, 0.1))
    p.det.bbox = _mask_box(depth)
    R, t, _, _ = estimate(p, _boxed(pn, builtin_set), K, 0.4, image_size=(640, 480))
    side = min(p.det.bbox[2], p.det.bbox[3]) + 1
    assert abs(t[2] - T_GT[2]) < T_GT[2] / side
    angle = np.degrees(np.arccos(np.clip((np.trace(R.T @ R_GT) - 1) / 2, -1, 1)))
    assert angle < 2 * np.degrees(0.5 / 40)


def test_the_box_pulls_in_the_depth_of_shrunk_keypoints(scene, builtin_set):
    """Keypoints shrunk 10 % about their centroid put PnP's object ~10 % too far; the box,
    which the shrink does not touch, pulls the depth in."""
    pn, depth = scene
    p = _pred(pn, depth, (0.1, 0.1, 0.1))
    c = p.keypoints.reshape(-1, 2).mean(axis=0)
    p.keypoints = c + 0.9 * (p.keypoints - c)
    p.det.bbox = _mask_box(depth)
    _, t0, _, _ = estimate(p, pn, K, 0.4)
    assert t0[2] / T_GT[2] > 1.08
    boxed = _boxed(pn, builtin_set)
    _, t1, _, _ = estimate(p, boxed, K, 0.4, image_size=(640, 480))
    assert abs(t1[2] - T_GT[2]) < 0.5 * abs(t0[2] - T_GT[2])
    # without the image size (or the hull) the pose stays PnP's
    np.testing.assert_array_equal(estimate(p, boxed, K, 0.4)[1], t0)


def test_icp_starts_from_pnp_and_the_box_fit_stays_where_icp_does_not_refine(scene, builtin_set):
    pn, depth = scene
    p = _pred(pn, depth, (0.1, 0.1, 0.1), noise_px=2.0, seed=3)
    p.det.bbox = _mask_box(depth)
    both = _boxed(pn, builtin_set)
    both.surface = pn.surface
    size = (640, 480)
    R0, t0, _, refined0 = estimate(p, pn, K, 0.4, depth=depth, sigma_icp=0.4)
    R1, t1, _, refined1 = estimate(p, both, K, 0.4, depth=depth, sigma_icp=0.4, image_size=size)
    assert refined0 and refined1
    np.testing.assert_array_equal(t1, t0)  # the same ICP from the same PnP pose
    np.testing.assert_array_equal(R1, R0)
    # gated off (sigma_icp below ||sigma_valid||): the box fit's pose, as without depth
    R2, t2, _, refined2 = estimate(p, both, K, 0.4, depth=depth, sigma_icp=0.1, image_size=size)
    R3, t3, _, _ = estimate(p, both, K, 0.4, image_size=size)
    assert not refined2
    np.testing.assert_array_equal(t2, t3)
    np.testing.assert_array_equal(R2, R3)
    assert np.linalg.norm(t3 - estimate(p, pn, K, 0.4)[1]) > 0  # and it is not PnP's
