"""Point-to-plane ICP against rendered depth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from evaluation.bop import load_model
from evaluation.raster import CpuRenderer
from model.icp import ModelSurface, align_centroids, backproject, icp

K = np.array([[572.4, 0.0, 325.3], [0.0, 573.6, 242.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def bracket(builtin_set):
    """The asymmetric built-in l_bracket (id 10) and its depth at a known pose."""
    mesh = load_model(builtin_set.model_path(10))
    r = CpuRenderer(640, 480)
    r.add_model(10, mesh.vertices, mesh.faces)
    R = Rotation.from_euler("xyz", [30, -20, 50], degrees=True).as_matrix()
    t = np.array([20.0, -10.0, 600.0])
    return mesh, R, t, r.render_depth(10, R, t, K)


def test_backproject_inverts_the_projection(bracket):
    depth = bracket[3]
    pts = backproject(depth, K)
    # every back-projected point reprojects into the centre of its own pixel
    q = pts @ K.T
    uv = q[:, :2] / q[:, 2:]
    y, x = np.nonzero(depth > 0)
    assert uv == pytest.approx(np.column_stack([x + 0.5, y + 0.5]), abs=1e-9)
    assert pts[:, 2] == pytest.approx(depth[y, x])


@pytest.mark.parametrize("offset_mm, angle_deg", [((6.0, -4.0, 10.0), 4.0), ((-8.0, 5.0, -12.0), 6.0)])
def test_icp_recovers_a_known_offset(bracket, offset_mm, angle_deg):
    mesh, R, t, depth = bracket
    surface = ModelSurface.from_mesh(mesh, 4000)
    axis = np.array([0.6, 0.8, 0.0])
    R0 = Rotation.from_rotvec(np.deg2rad(angle_deg) * axis).as_matrix() @ R
    res = icp(backproject(depth, K), surface, R0, t + offset_mm, max_distance=30.0)
    angle = np.rad2deg(np.linalg.norm(Rotation.from_matrix(res.R @ R.T).as_rotvec()))
    assert res.converged
    # the surface samples are ~1.5 mm apart; the plane fit is far finer than that
    assert np.linalg.norm(res.t - t) < 0.3 and angle < 0.2


def test_icp_without_enough_points_keeps_the_pose(bracket):
    mesh, R, t, _ = bracket
    res = icp(np.zeros((3, 3)), ModelSurface.from_mesh(mesh, 500), R, t, max_distance=30.0)
    assert not res.converged and np.array_equal(res.R, R) and np.array_equal(res.t, t)


def test_a_start_beyond_the_gate_is_recovered_from_the_depth_centroid(bracket):
    """80 mm off (the gate is 0.25 d = 27 mm): ICP from there finds no match; from the aligned
    centroids the translation is within the gate and ICP converges to the true pose."""
    mesh, R, t, depth = bracket
    surface = ModelSurface.from_mesh(mesh, 4000)
    obs = backproject(depth, K)
    gate = 0.25 * 109.9
    R0 = Rotation.from_rotvec(np.deg2rad(5.0) * np.array([0.0, 0.6, 0.8])) .as_matrix() @ R
    t0 = t + np.array([60.0, -30.0, 45.0])
    far = icp(obs, surface, R0, t0, max_distance=gate)
    assert far.inlier_fraction < 0.3
    start = align_centroids(obs, surface, R0, t0)
    assert np.linalg.norm(start - t) < gate  # the centroid start lies within the gate
    res = icp(obs, surface, R0, start, max_distance=gate)
    angle = np.rad2deg(np.linalg.norm(Rotation.from_matrix(res.R @ R.T).as_rotvec()))
    assert res.converged and np.linalg.norm(res.t - t) < 0.3 and angle < 0.2
