"""The simulation (slam.simulate): its noise has the configured statistics and what
it writes is a valid BOP dataset with a consistent results file and sidecar."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from evaluation import bop
from evaluation.geometry.transforms import inv_T
from robot import kinematics as K
from slam import simulate as S

INFOS = S.synthetic_infos()


def test_detection_noise_statistics():
    """Body-frame noise [w; v] ~ N(0, s diag(sr^2, st^2)) with s ~ U(0.5, 1.5): per-axis
    variance E[s] st^2 = st^2 (E[s] = 1). Checked on 4000 draws within 10 %."""
    rng = np.random.default_rng(0)
    sim = S.SimConfig(rot_sigma_deg=2.0, trans_sigma_mm=5.0)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=3).as_matrix()
    T[:3, 3] = [10.0, -20.0, 500.0]
    v, w = [], []
    for _ in range(4000):
        d = S.noisy_measurement(rng, T, INFOS[5], 5, sim, outlier=False)
        v.append(T[:3, :3].T @ (d.t - T[:3, 3]))
        w.append(Rotation.from_matrix(T[:3, :3].T @ d.R).as_rotvec())
    np.testing.assert_allclose(np.std(v, axis=0), 5.0, rtol=0.1)
    np.testing.assert_allclose(np.std(w, axis=0), np.deg2rad(2.0), rtol=0.1)


def test_outliers_and_symmetric_flips():
    rng = np.random.default_rng(1)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 500.0]
    exact = S.SimConfig(rot_sigma_deg=0.0, trans_sigma_mm=0.0, outlier_deg=30.0, outlier_mm=20.0)
    d = S.noisy_measurement(rng, T, INFOS[5], 5, exact, outlier=True)
    assert abs(np.rad2deg(np.linalg.norm(Rotation.from_matrix(d.R).as_rotvec())) - 30.0) < 1e-9
    assert abs(np.linalg.norm(d.t - T[:3, 3]) - 20.0) < 1e-9
    # a continuous-z object reported as a random rotation about z: same axis and centre
    for _ in range(5):
        d = S.noisy_measurement(rng, T, INFOS[1], 1, exact, outlier=False)
        np.testing.assert_allclose(d.R[:, 2], [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(d.t, T[:3, 3], atol=1e-9)
        assert list(d.valid_axes) == [False, False, True]


def test_noisy_joints_move_the_fk_cameras():
    sim = S.SimConfig(joint_sigma_deg=0.1)
    sc = S.synthetic_scene(np.random.default_rng(2), 3, 6, sim, infos=INFOS)
    np.testing.assert_allclose(sc.T_wc_true, K.camera_pose(sc.joints_true, sc.T_flange_cam), atol=1e-9)
    meas = np.array([f.T_wc for f in sc.frames])
    np.testing.assert_allclose(meas, K.camera_pose(sc.joints_meas, sc.T_flange_cam), atol=1e-9)
    d = np.linalg.norm(meas[:, :3, 3] - sc.T_wc_true[:, :3, 3], axis=1)
    assert 0.05 < np.median(d) < 20.0  # 0.1 deg over ~1 m of arm is a few mm
    # every true camera looks at the objects: their centres are in front of it
    for T in sc.T_wc_true:
        assert np.all((inv_T(T) @ np.c_[sc.T_wm[:, :3, 3], np.ones(3)].T)[2] > 100.0)


def test_written_dataset_reads_back(tmp_path):
    sim = S.SimConfig(joint_sigma_deg=0.05)
    scenes = [S.synthetic_scene(np.random.default_rng(k), 4, 5, sim, infos=INFOS) for k in range(2)]
    res = S.write_simulation(tmp_path, scenes, INFOS)
    assert res.name == "sim_sim-test.csv"
    ests = bop.read_results(res)
    uncs = bop.read_uncertainty(bop.uncertainty_path(res), ests)
    assert len(ests) == len(uncs) == 2 * 4 * 5
    assert bop.list_scenes(tmp_path, "test") == [1, 2]
    for s, sc in zip((1, 2), scenes):
        sdir = bop.scene_dir(tmp_path, "test", s)
        robot = bop.read_scene_robot(sdir / "scene_robot.json")
        gt = bop.read_scene_gt(sdir / "scene_gt.json")
        cams = bop.read_scene_camera(sdir / "scene_camera.json")
        for k, im in enumerate(sorted(gt)):
            np.testing.assert_allclose(robot.frames[im].joints, sc.joints_meas[k])  # the noisy readings
            T_cw = inv_T(sc.T_wc_true[k])
            np.testing.assert_allclose(cams[im].R_w2c, T_cw[:3, :3], atol=1e-12)
            for g, T in zip(gt[im], sc.T_wm):
                np.testing.assert_allclose(g.t, (T_cw @ T)[:3, 3], atol=1e-9)
    targets = bop.read_targets(bop.targets_path(tmp_path, "test"))
    assert len(targets) == 2 * 5 * 4  # 4 different object ids per image
    assert set(bop.read_models_info(tmp_path / "models" / "models_info.json")) == set(INFOS)
