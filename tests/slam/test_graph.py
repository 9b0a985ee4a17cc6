"""The factor graph and its solvers (slam.graph, slam.solve, slam.association).

Expected values come from the construction of each case: exact measurements of a
known scene must give that scene back; N independent views with noise sigma average
to an error ~ sigma / sqrt(N); a least-squares average of N - 1 exact views and one
view rotated by 30 deg is off by ~30 / N deg, while a robust kernel bounds the
outlier's pull (derivations in the tests).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from evaluation.geometry.transforms import inv_T, look_at, make_T
from slam import graph as G
from slam import simulate as S
from slam.association import associate
from slam.config import load_config
from slam.forms import ObjectForm
from slam.solve import refine_sequence, resolve_forms
from slam.types import Frame, PoseMeasurement

INFOS = S.synthetic_infos()  # 1 continuous z, 2 continuous + flip, 3 C4, 4 D2, 5 and 6 asymmetric
TARGET = np.array([550.0, 0.0, 0.0])


def _cameras(n: int, rng: np.random.Generator, radius: float = 450.0) -> np.ndarray:
    """(n, 4, 4) cameras on an arc above TARGET, looking at it."""
    out = []
    for az in np.linspace(-0.8, 0.8, n) + np.pi:
        el = rng.uniform(0.7, 1.1)
        eye = TARGET + radius * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        out.append(look_at(eye, TARGET + rng.normal(size=3) * 10))
    return np.array(out)


def _frames(T_wc: np.ndarray, dets: list[list[PoseMeasurement]], cfg) -> list[Frame]:
    cov = G.camera_covariance(cfg, mode="fixed")
    return [Frame(im_id=i, T_wc=T, cov=cov, measurements=tuple(d)) for i, (T, d) in enumerate(zip(T_wc, dets))]


def _observe(T_wc: np.ndarray, T_wm: np.ndarray, obj_id: int, noise: np.ndarray | None = None) -> PoseMeasurement:
    """The detection of a model at T_wm (4, 4) from camera T_wc, with T_cm @ noise."""
    T = inv_T(T_wc) @ T_wm @ (np.eye(4) if noise is None else noise)
    return PoseMeasurement(obj_id=obj_id, R=T[:3, :3], t=T[:3, 3])


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.rad2deg(np.linalg.norm(Rotation.from_matrix(Ra.T @ Rb).as_rotvec())))


# --------------------------------------------------------------------------- exact measurements
@pytest.mark.parametrize("mode", ["isam2", "batch"])
def test_exact_measurements_return_the_ground_truth(mode):
    """No noise anywhere (joints, poses), symmetric objects reported as random
    equivalents: poses come back exactly, up to the object's symmetry."""
    sim = S.SimConfig(rot_sigma_deg=0.0, trans_sigma_mm=0.0, joint_sigma_deg=0.0, flip_rate=1.0)
    sc = S.synthetic_scene(np.random.default_rng(3), 6, 8, sim, infos=INFOS)
    cfg = load_config(None, **{"solver.mode": mode})
    res = refine_sequence(sc.frames, resolve_forms(INFOS, sc.frames, cfg), cfg)
    np.testing.assert_allclose(res.cameras, sc.T_wc_true, atol=1e-6)
    match = S.match_landmarks(sc, res.observations)
    assert len(res.landmarks) == 6 and sorted(match.values()) == list(range(6))
    for lm in res.landmarks:
        T_gt = sc.T_wm[match[lm.index]]
        f = lm.form
        # the form's centre and (for every symmetric form) its axis: exact
        np.testing.assert_allclose(lm.R @ f.centre + lm.t, T_gt[:3, :3] @ f.centre + T_gt[:3, 3], atol=1e-6)
        if f.kind == "pose":
            assert _angle_deg(lm.R, T_gt[:3, :3]) < 1e-6
        elif f.kind == "snap":  # T_gt S for one S of the group
            assert min(_angle_deg(lm.R, T_gt[:3, :3] @ Rs) for Rs in f.sym_R) < 1e-6
        else:
            a_gt = T_gt[:3, :3] @ f.axis
            assert min(np.linalg.norm(lm.R @ f.axis - a_gt), np.linalg.norm(lm.R @ f.axis + a_gt) if f.flip
                       else 1.0) < 1e-8


# --------------------------------------------------------------------------- noise statistics
def test_refined_error_shrinks_like_one_over_sqrt_n():
    """One asymmetric object, N = 25 views with independent noise N(0, st^2) per axis and
    exact cameras: the refined position is the mean of N noisy positions, so its error
    is 1/sqrt(N) = 0.2 of a single view's on average. Over 6 objects, require < 0.4."""
    rng = np.random.default_rng(11)
    N, st, sr = 25, 6.0, np.deg2rad(3.0)
    cfg = load_config(None, **{"solver.mode": "batch", "camera.noise": "fixed", "camera.rot_sigma_deg": 1e-4,
                               "camera.trans_sigma_mm": 1e-3, "objects.trans_sigma_mm": 6.0,
                               "objects.rot_sigma_deg": 3.0})
    single_t, single_r, ref_t, ref_r = [], [], [], []
    for _ in range(6):
        T_wc = _cameras(N, rng)
        T_wm = make_T(Rotation.random(random_state=rng).as_matrix(), TARGET + rng.normal(size=3) * 30)
        dets, errs = [], []
        for T in T_wc:
            w, v = rng.normal(size=3) * sr, rng.normal(size=3) * st
            d = _observe(T, T_wm, 5, make_T(Rotation.from_rotvec(w).as_matrix(), v))
            dets.append([d])
            errs.append((np.linalg.norm(v), np.rad2deg(np.linalg.norm(w))))
        frames = _frames(T_wc, dets, cfg)
        res = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg)
        (lm,) = res.landmarks
        single_t.append(np.mean([e[0] for e in errs]))
        single_r.append(np.mean([e[1] for e in errs]))
        ref_t.append(np.linalg.norm(lm.t - T_wm[:3, 3]))
        ref_r.append(_angle_deg(lm.R, T_wm[:3, :3]))
    assert np.mean(ref_t) < 2.0 / np.sqrt(N) * np.mean(single_t)
    assert np.mean(ref_r) < 2.0 / np.sqrt(N) * np.mean(single_r)


# --------------------------------------------------------------------------- symmetric objects
def _axis_scene(n: int = 12, tilt_deg: float = 35.0):
    """A continuous-symmetric object (id 1, axis z) with a tilted axis, seen from n cameras;
    every view reports a different rotation about the axis (spread over 0..360 deg)."""
    rng = np.random.default_rng(5)
    T_wc = _cameras(n, rng)
    R = Rotation.from_rotvec([np.deg2rad(tilt_deg), 0.0, 0.0]).as_matrix()
    T_wm = make_T(R, TARGET)
    spins = np.deg2rad(np.linspace(0, 330, n))
    dets = [[_observe(T, T_wm, 1, make_T(Rotation.from_rotvec([0, 0, s]).as_matrix(), np.zeros(3)))]
            for T, s in zip(T_wc, spins)]
    return T_wc, T_wm, dets


def _graph(frames, forms, cfg):
    """The whole graph of a sequence as the solvers see it: (factors, initial values)."""
    landmarks: list = []
    graph, values = G.base_graph(cfg)
    for i, fr in enumerate(frames):
        obs, _ = associate(landmarks, i, fr.T_wc, list(fr.measurements), forms, 0.5)
        g, v = G.frame_graph(i, fr.T_wc, fr.cov, obs, landmarks, cfg, frames[i - 1].T_wc if i else None)
        graph.push_back(g)
        values.insert(v)
    return graph, values


def test_symmetric_axis_recovered_and_rotation_about_it_left_free():
    T_wc, T_wm, dets = _axis_scene()
    cfg = load_config(None, **{"solver.mode": "batch"})
    frames = _frames(T_wc, dets, cfg)
    forms = resolve_forms(INFOS, frames, cfg)
    assert forms[1].kind == "axis"
    # the graph as the solver sees it: every measurement fits exactly -> zero residual,
    # although the measured rotations differ by up to 330 deg about the axis
    graph, values = _graph(frames, forms, cfg)
    sol = G.solve_batch(graph, values, cfg)
    assert graph.error(sol) < 1e-9
    res = refine_sequence(frames, forms, cfg)
    (lm,) = res.landmarks
    np.testing.assert_allclose(lm.axis, T_wm[:3, 2], atol=1e-8)  # model z in the world
    np.testing.assert_allclose(lm.R @ forms[1].centre + lm.t, T_wm[:3, :3] @ forms[1].centre + T_wm[:3, 3],
                               atol=1e-6)
    # the rotation about the axis is that of one of the single-view estimates
    measured = [fr.T_wc[:3, :3] @ fr.measurements[0].R for fr in frames]
    assert min(_angle_deg(lm.R, Rm) for Rm in measured) < 1e-6


def test_a_depth_error_does_not_tilt_the_axis():
    """The two-point form's axis point is tied to the centre by the measured offset
    R_wc R (u a), whose noise is isotropic: every view reports the exact rotation of an object
    lying flat (axis up, close to the cameras' lines of sight) but its own error of up to
    +-60 mm along its line of sight. By construction the offsets agree exactly, so the
    fused axis is the true one and only the centre absorbs the depth errors (least squares
    over the centre factors alone: the offset factors are zero at any centre)."""
    rng = np.random.default_rng(11)
    T_wc = _cameras(10, rng)
    T_wm = make_T(np.eye(3), TARGET)
    dets = []
    for T, err in zip(T_wc, rng.uniform(-60, 60, len(T_wc))):
        m = _observe(T, T_wm, 1)
        dets.append([replace(m, t=m.t * (1 + err / np.linalg.norm(m.t)))])  # along the line of sight
    cfg = load_config(None, **{"solver.mode": "batch", "robust.kernel": "none"})
    frames = _frames(T_wc, dets, cfg)
    forms = resolve_forms(INFOS, frames, cfg)
    assert forms[1].kind == "axis"
    (lm,) = refine_sequence(frames, forms, cfg).landmarks
    assert np.degrees(np.arccos(min(1.0, abs(float(lm.axis @ [0, 0, 1.0]))))) < 0.01
    # the centre moved by less than the largest depth error
    assert np.linalg.norm(lm.R @ forms[1].centre + lm.t - TARGET) < 60.0


def test_the_same_measurements_as_a_pose_do_not_fit():
    """Control for the test above: an SE(3) factor form forces one rotation, so the
    spread of rotations about the axis leaves a large residual."""
    T_wc, _, dets = _axis_scene()
    cfg = load_config(None, **{"solver.mode": "batch"})
    frames = _frames(T_wc, dets, cfg)
    forms = {1: ObjectForm(kind="pose", diameter=INFOS[1].diameter)}
    graph, values = _graph(frames, forms, cfg)
    assert graph.error(G.solve_batch(graph, values, cfg)) > 100.0


def test_flipped_axis_estimates_are_put_on_the_same_side():
    """Object 2 (continuous z + a half turn about x): views alternately report the axis
    upside down; the refined axis is the true one (up to sign) exactly."""
    rng = np.random.default_rng(9)
    T_wc = _cameras(10, rng)
    T_wm = make_T(Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix(), TARGET)
    flip = make_T(Rotation.from_rotvec([np.pi, 0, 0]).as_matrix(), np.zeros(3))
    dets = [[_observe(T, T_wm, 2, flip if i % 2 else None)] for i, T in enumerate(T_wc)]
    cfg = load_config(None, **{"solver.mode": "batch"})
    frames = _frames(T_wc, dets, cfg)
    res = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg)
    (lm,) = res.landmarks
    assert abs(float(lm.axis @ T_wm[:3, 2])) > 1 - 1e-9
    assert [o.sign for obs in res.observations for o in obs] == [1.0, -1.0] * 5


# --------------------------------------------------------------------------- solvers agree
@pytest.mark.parametrize("kernel", ["none", "cauchy"])
def test_isam2_equals_batch(kernel):
    """Same graph, same optimum: landmarks within 0.01 mm and 0.01 deg, cameras within
    0.01 mm (the documented tolerance)."""
    sim = S.SimConfig(joint_sigma_deg=0.05, outlier_rate=0.1)
    sc = S.synthetic_scene(np.random.default_rng(21), 8, 30, sim, infos=INFOS)
    out = {}
    for mode in ("isam2", "batch"):
        cfg = load_config(None, **{"solver.mode": mode, "robust.kernel": kernel})
        out[mode] = refine_sequence(sc.frames, resolve_forms(INFOS, sc.frames, cfg), cfg)
    a, b = out["isam2"], out["batch"]
    assert len(a.landmarks) == len(b.landmarks) == 8
    for x, y in zip(a.landmarks, b.landmarks):
        assert np.linalg.norm(x.t - y.t) < 0.01
        assert _angle_deg(x.R, y.R) < 0.01
    assert np.abs(a.cameras[:, :3, 3] - b.cameras[:, :3, 3]).max() < 0.01
    assert len(a.update_times) == 30 and len(b.update_times) == 0


# --------------------------------------------------------------------------- robust kernels
def test_robust_kernel_rejects_a_30_degree_outlier():
    """N = 10 exact views of an asymmetric object, one rotated by 30 deg about a fixed
    axis. Least squares (equal weights, small angles): error = 30 / N = 3 deg. Huber
    (k = 3, sigma_r = 2 deg): the outlier's pull is capped at k sigma, so
    (N - 1) d / sigma = k -> d = k sigma / (N - 1) = 0.67 deg. Cauchy: its influence
    ~ k^2 / r with r = 15 -> d ~ 0.6 sigma / 9 = 0.13 deg. Require LS in [2.4, 3.6]
    deg and both robust kernels < 1 deg."""
    rng = np.random.default_rng(2)
    N = 10
    T_wc = _cameras(N, rng)
    T_wm = make_T(Rotation.random(random_state=4).as_matrix(), TARGET)
    out_rot = make_T(Rotation.from_rotvec(np.deg2rad(30.0) * np.array([0.0, 0.6, 0.8])).as_matrix(), np.zeros(3))
    dets = [[_observe(T, T_wm, 5, out_rot if i == N // 2 else None)] for i, T in enumerate(T_wc)]
    errs = {}
    for kernel in ("none", "huber", "cauchy"):
        cfg = load_config(None, **{"solver.mode": "isam2", "robust.kernel": kernel, "robust.k": 3.0,
                                   "objects.rot_sigma_deg": 2.0, "objects.trans_sigma_mm": 5.0})
        frames = _frames(T_wc, dets, cfg)
        (lm,) = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg).landmarks
        errs[kernel] = _angle_deg(lm.R, T_wm[:3, :3])
    assert 2.4 < errs["none"] < 3.6
    assert errs["huber"] < 1.0 and errs["cauchy"] < 1.0


# --------------------------------------------------------------------------- data association
def test_two_instances_of_one_object_stay_two_landmarks():
    """Two copies of object 5 (diameter 110 mm, gate 55 mm) 160 mm apart, noisy views in
    shuffled order, plus one detection 400 mm away from both: three landmarks, the two
    instances with every view each and the stray one with one view."""
    rng = np.random.default_rng(8)
    N = 15
    T_wc = _cameras(N, rng)
    A = make_T(Rotation.random(random_state=1).as_matrix(), TARGET + [80.0, 0.0, 0.0])
    B = make_T(Rotation.random(random_state=2).as_matrix(), TARGET - [80.0, 0.0, 0.0])
    dets = []
    for i, T in enumerate(T_wc):
        d = [_observe(T, A, 5, make_T(Rotation.from_rotvec(rng.normal(size=3) * 0.05).as_matrix(),
                                      rng.normal(size=3) * 6)) for _ in range(1)]
        d += [_observe(T, B, 5, make_T(np.eye(3), rng.normal(size=3) * 6))]
        if rng.uniform() < 0.5:
            d = d[::-1]
        if i == 7:
            d.append(_observe(T, A @ make_T(np.eye(3), [0.0, 400.0, 0.0]), 5))
        dets.append(d)
    cfg = load_config(None, **{"solver.mode": "isam2"})
    frames = _frames(T_wc, dets, cfg)
    res = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg)
    assert sorted(lm.n_obs for lm in res.landmarks) == [1, N, N]
    for gt in (A, B):
        near = min(res.landmarks, key=lambda lm: np.linalg.norm(lm.t - gt[:3, 3]))
        assert near.n_obs == N and np.linalg.norm(near.t - gt[:3, 3]) < 10.0


def test_duplicate_detection_in_one_frame_is_dropped():
    rng = np.random.default_rng(1)
    T_wc = _cameras(4, rng)
    A = make_T(np.eye(3), TARGET)
    dets = [[_observe(T, A, 6), _observe(T, A, 6, make_T(np.eye(3), [2.0, 0.0, 0.0]))] for T in T_wc]
    cfg = load_config(None)
    frames = _frames(T_wc, dets, cfg)
    res = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg)
    assert len(res.landmarks) == 1 and res.dropped == 4


def test_fk_camera_covariance_is_the_joint_noise_propagation_plus_floor():
    """The camera factor's covariance: J diag(sigma_q^2) J^T + floor^2, checked against
    a Monte-Carlo of FK with noisy joints (body-frame deltas, 20k samples, 10 %)."""
    from robot import kinematics as K
    from robot.scan import hand_eye

    cfg = load_config(None, **{"camera.joint_sigma_deg": 0.5, "camera.floor_rot_deg": 1e-6,
                               "camera.floor_trans_mm": 1e-6})
    q = K.Q_READY + 0.1
    T_fc = hand_eye()
    cov = G.camera_covariance(cfg, q, T_fc)
    rng = np.random.default_rng(0)
    T0 = K.camera_pose(q, T_fc)
    Ts = K.camera_pose(q + rng.normal(size=(20000, 7)) * np.deg2rad(0.5), T_fc)
    d = np.concatenate([Rotation.from_matrix(T0[:3, :3].T @ Ts[:, :3, :3]).as_rotvec(),
                        (Ts[:, :3, 3] - T0[:3, 3]) @ T0[:3, :3]], axis=1)
    emp = np.cov(d.T)
    diag = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(np.sqrt(np.diag(emp)), diag, rtol=0.1)


def test_sigma_valid_norm_weights_the_views():
    """Covariance s diag(...) (isotropic, no robust kernel): two views of an object, exact
    rotations, positions 12 mm apart with s = 0.5 and s = 2: the estimate is the
    information-weighted mean,
    t = (t1 / s1 + t2 / s2) / (1 / s1 + 1 / s2), i.e. 12 * (1/2) / (2 + 1/2) = 2.4 mm from t1."""
    rng = np.random.default_rng(3)
    T_wc = _cameras(2, rng)
    A = make_T(Rotation.random(random_state=5).as_matrix(), TARGET)
    shift = np.array([12.0, 0.0, 0.0])
    d1 = replace(_observe(T_wc[0], A, 5), sigma_norm=0.5)
    d2 = replace(_observe(T_wc[1], A @ make_T(np.eye(3), A[:3, :3].T @ shift), 5), sigma_norm=2.0)
    cfg = load_config(None, **{"solver.mode": "batch", "camera.noise": "fixed", "camera.rot_sigma_deg": 1e-5,
                               "camera.trans_sigma_mm": 1e-4, "objects.range_ratio": 1.0, "robust.kernel": "none"})
    frames = _frames(T_wc, [[d1], [d2]], cfg)
    (lm,) = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg).landmarks
    np.testing.assert_allclose(lm.t, A[:3, 3] + 2.4 / 12.0 * shift, atol=1e-4)


def test_cyclic_object_rotation_about_its_axis_is_the_circular_mean():
    """Object 3 (4-fold about z, axis form): views report GT Rz(k 90 + d) with k random
    and d = +-2 deg alternating (mean 0). The output's angle about the axis is the
    circular mean of 4 x angle / 4, i.e. the truth modulo 90 deg (d averages out);
    a single view would be 2 deg off."""
    rng = np.random.default_rng(6)
    N = 8
    T_wc = _cameras(N, rng)
    T_wm = make_T(Rotation.from_rotvec([0.4, 0.1, 0.0]).as_matrix(), TARGET)
    dets = []
    for i, T in enumerate(T_wc):
        ang = 90.0 * rng.integers(4) + (2.0 if i % 2 else -2.0)
        dets.append([_observe(T, T_wm, 3, make_T(Rotation.from_euler("z", ang, degrees=True).as_matrix(),
                                                  np.zeros(3)))])
    cfg = load_config(None, **{"solver.mode": "batch"})
    frames = _frames(T_wc, dets, cfg)
    forms = resolve_forms(INFOS, frames, cfg)
    assert forms[3].kind == "axis" and forms[3].order == 4
    (lm,) = refine_sequence(frames, forms, cfg).landmarks
    err = min(_angle_deg(lm.R, T_wm[:3, :3] @ Rotation.from_euler("z", 90 * k, degrees=True).as_matrix())
              for k in range(4))
    assert err < 1e-6


def test_uncertainty_pattern_selects_the_axis_form():
    """symmetry.from_uncertainty: asymmetric object 5 whose estimates have only the y
    primitive valid gets the axis form about model y; without the option it stays a pose."""
    d = replace(_observe(np.eye(4), make_T(np.eye(3), [0.0, 0.0, 500.0]), 5),
                valid_axes=np.array([False, True, False]))
    frames = [Frame(im_id=0, T_wc=np.eye(4), cov=np.eye(6), measurements=(d, d))]
    on = resolve_forms(INFOS, frames, load_config(None, **{"symmetry.from_uncertainty": True}))
    assert on[5].kind == "axis" and list(on[5].axis) == [0.0, 1.0, 0.0]
    assert resolve_forms(INFOS, frames, load_config(None))[5].kind == "pose"


def test_structural_chain_factor_does_not_move_the_optimum():
    """The chain factor between consecutive cameras has sigma 1e4: information 1e-8,
    against >= 10 (1 / (0.3 mm)^2) of a camera factor, so the optimum moves by well
    under 1e-6 mm."""
    sc = S.synthetic_scene(np.random.default_rng(12), 5, 12, S.SimConfig(joint_sigma_deg=0.05), infos=INFOS)
    res = [refine_sequence(sc.frames, resolve_forms(INFOS, sc.frames, cfg), cfg)
           for cfg in (load_config(None, **{"solver.mode": "batch", "solver.chain_sigma": s}) for s in (0.0, 1e4))]
    for x, y in zip(res[0].landmarks, res[1].landmarks):
        assert np.linalg.norm(x.t - y.t) < 1e-6 and _angle_deg(x.R, y.R) < 1e-6


# --------------------------------------------------------------------------- line of sight
def test_sight_distance_scales_only_the_component_along_the_line_of_sight():
    """d = 3 across + 40 along a unit line of sight, ratio 10: sqrt(3^2 + (40 / 10)^2) = 5;
    ratio 1 is the Euclidean length sqrt(3^2 + 40^2)."""
    from slam.association import sight_distance

    los = np.array([0.0, 0.6, 0.8])
    across = np.array([1.0, 0.0, 0.0])
    d = 3.0 * across + 40.0 * los
    assert sight_distance(d, los, 10.0) == pytest.approx(5.0)
    assert sight_distance(d, los, 1.0) == pytest.approx(np.hypot(3.0, 40.0))
    assert sight_distance(np.stack([d, 40.0 * los]), los, np.array([10.0, 40.0])) == pytest.approx([5.0, 1.0])


def test_pose_covariance_stretches_the_line_of_sight_in_the_measured_object_frame():
    """Translation block: eigenvalue (k st)^2 on R^T l (l the camera's unit line of sight to
    the centre), st^2 across; rotation block sr^2 I."""
    R = Rotation.from_rotvec([0.3, -0.5, 0.9]).as_matrix()
    c = np.array([40.0, -30.0, 500.0])
    cov = G.pose_covariance(R, c, 0.02, 6.0, 30.0)
    np.testing.assert_allclose(cov[:3, :3], 0.02 ** 2 * np.eye(3), atol=1e-15)
    assert np.abs(cov[:3, 3:]).max() == 0.0
    w, V = np.linalg.eigh(cov[3:, 3:])
    np.testing.assert_allclose(w, [36.0, 36.0, 36.0 * 900.0], rtol=1e-9)
    l_obj = R.T @ c / np.linalg.norm(c)
    assert abs(float(V[:, 2] @ l_obj)) == pytest.approx(1.0)


@pytest.mark.parametrize("kind", [5, 1])  # pose form (asymmetric), axis form (continuous z)
def test_views_with_depth_errors_meet_where_their_lines_of_sight_cross(kind):
    """Two views ~60 deg apart, exact rotations, each centre off by a depth error along its
    own line of sight (+60 mm, -40 mm). With range_ratio k the optimum is the truth up to
    O(error / k^2) (both lines pass through it): < 0.05 mm at k = 100. The isotropic
    factor (k = 1) puts it between the two measured centres instead, > 10 mm off. The
    association joins them in both cases (gate 3 diameters)."""
    rng = np.random.default_rng(8)
    T_wc = _cameras(2, rng)
    A = make_T(Rotation.random(random_state=2).as_matrix(), TARGET)
    dets = []
    for T, err in zip(T_wc, (60.0, -40.0)):
        d = _observe(T, A, kind)
        dets.append([replace(d, t=d.t + err * d.t / np.linalg.norm(d.t))])
    centre = {}
    for k in (100.0, 1.0):
        cfg = load_config(None, **{"solver.mode": "batch", "camera.noise": "fixed", "camera.rot_sigma_deg": 1e-5,
                                   "camera.trans_sigma_mm": 1e-4, "objects.range_ratio": k, "robust.kernel": "none",
                                   "association.gate": 3.0})
        frames = _frames(T_wc, dets, cfg)
        (lm,) = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg).landmarks
        centre[k] = lm.t + lm.R @ (lm.form.centre if kind == 1 else np.zeros(3))
    assert np.linalg.norm(centre[100.0] - TARGET) < 0.05
    assert np.linalg.norm(centre[1.0] - TARGET) > 10.0


def test_depth_refined_measurements_stay_isotropic():
    """A measurement refined on depth gets range ratio 1 whatever objects.range_ratio says:
    two depth-refined views with the depth errors above land between the measured centres
    (the isotropic optimum, the mean here: s = 1 each), not on the lines' crossing."""
    rng = np.random.default_rng(8)
    T_wc = _cameras(2, rng)
    A = make_T(Rotation.random(random_state=2).as_matrix(), TARGET)
    dets, world = [], []
    for T, err in zip(T_wc, (60.0, -40.0)):
        d = _observe(T, A, 5)
        d = replace(d, t=d.t + err * d.t / np.linalg.norm(d.t), depth_refined=True)
        dets.append([d])
        world.append(T[:3, :3] @ d.t + T[:3, 3])
    cfg = load_config(None, **{"solver.mode": "batch", "camera.noise": "fixed", "camera.rot_sigma_deg": 1e-5,
                               "camera.trans_sigma_mm": 1e-4, "objects.range_ratio": 100.0,
                               "robust.kernel": "none", "association.gate": 3.0})
    frames = _frames(T_wc, dets, cfg)
    (lm,) = refine_sequence(frames, resolve_forms(INFOS, frames, cfg), cfg).landmarks
    np.testing.assert_allclose(lm.t, np.mean(world, axis=0), atol=1e-3)


def test_association_centre_is_where_the_lines_of_sight_meet():
    """The front end's landmark centre with range ratio k: argmin sum (x - c_i)^T W_i (x - c_i);
    for two views whose centres err only in depth it is the crossing of their lines of
    sight up to O(error / k^2); with k = 1 it is the mean of the centres."""
    from slam.association import Landmark
    from slam.forms import object_form

    rng = np.random.default_rng(8)
    T_wc = _cameras(2, rng)
    A = make_T(np.eye(3), TARGET)
    forms = {5: object_form(INFOS[5])}
    for k, want in ((1e3, None), (1.0, "mean")):
        landmarks: list[Landmark] = []
        cs = []
        for i, (T, err) in enumerate(zip(T_wc, (60.0, -40.0))):
            d = _observe(T, A, 5)
            d = replace(d, t=d.t + err * d.t / np.linalg.norm(d.t))
            cs.append(T[:3, :3] @ (d.R @ forms[5].centre + d.t) + T[:3, 3])
            associate(landmarks, i, T, [d], forms, gate=3.0, range_ratio=k)
        (lm,) = landmarks
        expect = np.mean(cs, axis=0) if want == "mean" else A[:3, :3] @ forms[5].centre + TARGET
        np.testing.assert_allclose(lm.centre, expect, atol=0.01)
