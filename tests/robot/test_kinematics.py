"""Tests of robot.kinematics (Franka Emika Panda, mm and rad).

Expected values are derived by hand below, independently of the DH code:

Zero pose, derived from the modified-DH table (T_i = RotX(alpha) TransX(a) RotZ(q) TransZ(d)):
- frame 1: Rx(0), d = 333           -> origin (0, 0, 333),   z1 = +z
- frame 2: Rx(-pi/2)                -> origin (0, 0, 333),   z2 = Rx(-pi/2) e_z = +y
- frame 3: Rx(+pi/2), d = 316       -> rotation back to identity, z3 = +z,
                                       origin (0, 0, 333 + 316) = (0, 0, 649)
- frame 4: Rx(+pi/2), a = 82.5      -> a is along x (untouched by Rx): origin (82.5, 0, 649),
                                       z4 = Rx(pi/2) e_z = -y
- frame 5: Rx(-pi/2), a = -82.5, d = 384 -> identity rotation, z5 = +z,
                                       origin (82.5 - 82.5, 0, 649 + 384) = (0, 0, 1033)
- frame 6: Rx(+pi/2)                -> origin (0, 0, 1033), z6 = -y
- frame 7: Rx(+pi/2), a = 88        -> rotation Rx(pi) = diag(1, -1, -1), z7 = -z,
                                       origin (88, 0, 1033)
- flange:  d = 107 along z7 = -z    -> origin (88, 0, 1033 - 107) = (88, 0, 926)
                                       = (88, 0, 333 + 316 + 384 - 107), R = diag(1, -1, -1):
                                       the flange z axis points down.
These joint axes / points at q = 0 give an independent product-of-exponentials model
(``_poe_fk`` below): T(q) = exp(S1 q1) ... exp(S7 q7) M, M = [diag(1,-1,-1), (88,0,926)].
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot import kinematics as K

Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])

# Hand-derived joint axes and points on them at q = 0 (see the module docstring), mm.
_AXES = np.array([[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]],
                 dtype=float)
_POINTS = np.array([[0, 0, 333], [0, 0, 333], [0, 0, 649], [82.5, 0, 649], [0, 0, 1033],
                    [0, 0, 1033], [88, 0, 1033]], dtype=float)
_M = np.array([[1, 0, 0, 88], [0, -1, 0, 0], [0, 0, -1, 926], [0, 0, 0, 1]], dtype=float)


def _rot_about(axis: np.ndarray, point: np.ndarray, angle: float) -> np.ndarray:
    """Rigid motion: rotation by angle about the line through point with direction axis."""
    T = np.eye(4)
    R = Rotation.from_rotvec(axis * angle).as_matrix()
    T[:3, :3] = R
    T[:3, 3] = point - R @ point
    return T


def _poe_fk(q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    for axis, point, angle in zip(_AXES, _POINTS, q):
        T = T @ _rot_about(axis, point, angle)
    return T @ _M


def _random_q(rng: np.random.Generator, n: int, margin: float = 0.0) -> np.ndarray:
    return rng.uniform(Q_MIN + margin, Q_MAX - margin, size=(n, 7))


def _body_delta(T0: np.ndarray, T1: np.ndarray) -> np.ndarray:
    """First-order body twist [omega; v] with T1 ~ T0 Exp(xi)."""
    R0 = T0[:3, :3]
    return np.concatenate([Rotation.from_matrix(R0.T @ T1[:3, :3]).as_rotvec(),
                           R0.T @ (T1[:3, 3] - T0[:3, 3])])


# --------------------------------------------------------------------------- constants
def test_limits_and_table_in_mm():
    np.testing.assert_array_equal(K.Q_MIN, Q_MIN)
    np.testing.assert_array_equal(K.Q_MAX, Q_MAX)
    # Franka's metres times 1000
    np.testing.assert_allclose(K.PANDA_DH[:, :2].ravel(),
                               1000 * np.array([0, .333, 0, 0, 0, .316, .0825, 0, -.0825, .384,
                                                0, 0, .088, 0, 0, .107]))


# --------------------------------------------------------------------------- forward kinematics
def test_fk_zero_pose():
    T = K.fk(np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], [88.0, 0.0, 333 + 316 + 384 - 107], atol=1e-9)
    np.testing.assert_allclose(T[:3, 3], [88.0, 0.0, 926.0], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)  # flange z points down
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])


def test_fk_all_zero_pose_axes_and_origins():
    frames = K.fk_all(np.zeros(7))
    assert frames.shape == (8, 4, 4)
    np.testing.assert_allclose(frames[:7, :3, 2], _AXES, atol=1e-12)
    # origins (0,0,333) (0,0,333) (0,0,649) (82.5,0,649) (0,0,1033) (0,0,1033) (88,0,1033)
    np.testing.assert_allclose(frames[:7, :3, 3], _POINTS, atol=1e-9)
    np.testing.assert_allclose(frames[7], _M, atol=1e-9)


def test_fk_ready_pose_planar_derivation():
    """q = [0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4].

    With q1 = q3 = q5 = 0 the arm stays in the x-z plane. Joint 2 (axis +y) turns by
    -pi/4, joint 4 (axis -y) by -3pi/4 = +3pi/4 about +y, joint 6 (axis -y) by pi/2 =
    -pi/2 about +y, so the cumulative angle about +y is -pi/4, then pi/2, then 0. A
    rotation by phi about +y maps (x, z) to (x cos phi + z sin phi, -x sin phi + z cos phi).
    Link vectors at q = 0 (x, z): joint 2 -> joint 4 (82.5, 316), joint 4 -> joint 6
    (-82.5, 384), joint 6 -> flange (88, -107); joint 2 sits at (0, 333).
    Joint 7 turns about the flange's own axis (-z after the chain), which moves the
    flange frame but not its origin: R = Rz(-pi/4) diag(1, -1, -1).
    """
    def rot_y(phi, v):
        x, z = v
        return np.array([x * np.cos(phi) + z * np.sin(phi), -x * np.sin(phi) + z * np.cos(phi)])

    p = np.array([0.0, 333.0])
    p = p + rot_y(-np.pi / 4, (82.5, 316.0))
    p = p + rot_y(-np.pi / 4 + 3 * np.pi / 4, (-82.5, 384.0))
    p = p + rot_y(-np.pi / 4 + 3 * np.pi / 4 - np.pi / 2, (88.0, -107.0))
    # numerically: x = (82.5 - 316)/sqrt2 + 384 + 88 = 306.89, z = 333 + (82.5 + 316)/sqrt2
    # + 82.5 - 107 = 590.28 (the well-known ready flange position (0.307, 0, 0.590) m)
    np.testing.assert_allclose(p, [306.8906, 590.2821], atol=1e-3)

    q = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
    T = K.fk(q)
    np.testing.assert_allclose(T[:3, 3], [p[0], 0.0, p[1]], atol=1e-9)
    c = np.cos(-np.pi / 4)
    s = np.sin(-np.pi / 4)
    R_expected = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    np.testing.assert_allclose(T[:3, :3], R_expected, atol=1e-12)
    np.testing.assert_allclose(K.Q_READY, q)


def test_fk_matches_independent_product_of_exponentials():
    rng = np.random.default_rng(0)
    for q in _random_q(rng, 20):
        np.testing.assert_allclose(K.fk(q), _poe_fk(q), atol=1e-9)


def test_fk_batched_matches_single():
    rng = np.random.default_rng(1)
    Q = _random_q(rng, 6)
    Tb = K.fk(Q)
    assert Tb.shape == (6, 4, 4)
    assert K.fk_all(Q.reshape(2, 3, 7)).shape == (2, 3, 8, 4, 4)
    for q, T in zip(Q, Tb):
        np.testing.assert_allclose(T, K.fk(q), atol=1e-12)
    np.testing.assert_allclose(K.fk_all(Q)[:, 7], Tb)


def test_fk_is_rigid():
    rng = np.random.default_rng(2)
    T = K.fk(_random_q(rng, 10))
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


@pytest.mark.parametrize("delta", [0.3, -1.1, 2.5])
def test_joint1_rotates_about_base_z(delta):
    rng = np.random.default_rng(3)
    q = _random_q(rng, 1)[0]
    q[0] = 0.2
    q2 = q.copy()
    q2[0] += delta
    Rz = np.eye(4)
    Rz[:2, :2] = [[np.cos(delta), -np.sin(delta)], [np.sin(delta), np.cos(delta)]]
    T, T2 = K.fk(q), K.fk(q2)
    np.testing.assert_allclose(T2[:3, 3], Rz[:3, :3] @ T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(T2, Rz @ T, atol=1e-9)
    # height and distance from the base z axis do not change
    assert T2[2, 3] == pytest.approx(T[2, 3], abs=1e-9)
    assert np.hypot(*T2[:2, 3]) == pytest.approx(np.hypot(*T[:2, 3]), abs=1e-9)


def test_camera_pose():
    rng = np.random.default_rng(4)
    q = _random_q(rng, 3)
    T_fc = np.eye(4)
    T_fc[:3, :3] = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    T_fc[:3, 3] = [30.0, -10.0, 50.0]
    Tc = K.camera_pose(q, T_fc)
    assert Tc.shape == (3, 4, 4)
    for i in range(3):
        np.testing.assert_allclose(Tc[i], _poe_fk(q[i]) @ T_fc, atol=1e-9)


# --------------------------------------------------------------------------- Jacobians
def test_jacobian_vs_central_differences():
    rng = np.random.default_rng(5)
    h = 1e-6
    for q in list(_random_q(rng, 5)) + [np.zeros(7), K.Q_READY.copy()]:
        J = K.jacobian(q)
        assert J.shape == (6, 7)
        Jfd = np.empty((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            Tp, Tm = K.fk(q + dq), K.fk(q - dq)
            # spatial angular velocity: log(R(q+h) R(q-h)^T) / 2h (base frame)
            Jfd[:3, i] = Rotation.from_matrix(Tp[:3, :3] @ Tm[:3, :3].T).as_rotvec() / (2 * h)
            Jfd[3:, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        np.testing.assert_allclose(J[:3], Jfd[:3], atol=1e-7)
        np.testing.assert_allclose(J[3:], Jfd[3:], atol=1e-4)  # mm/rad, entries ~ 1e2


def test_jacobian_batched():
    rng = np.random.default_rng(6)
    Q = _random_q(rng, 4)
    Jb = K.jacobian(Q)
    assert Jb.shape == (4, 6, 7)
    for q, J in zip(Q, Jb):
        np.testing.assert_allclose(J, K.jacobian(q), atol=1e-12)


def test_body_jacobian_vs_differences():
    rng = np.random.default_rng(7)
    h = 1e-6
    for q in _random_q(rng, 4):
        T0 = K.fk(q)
        Jb = K.body_jacobian(q)
        Jfd = np.empty((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            Jfd[:, i] = (_body_delta(T0, K.fk(q + dq)) - _body_delta(T0, K.fk(q - dq))) / (2 * h)
        np.testing.assert_allclose(Jb[:3], Jfd[:3], atol=1e-7)
        np.testing.assert_allclose(Jb[3:], Jfd[3:], atol=1e-4)


def test_body_jacobian_matches_gtsam_local_coordinates():
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(8)
    h = 1e-6
    q = _random_q(rng, 1)[0]
    P0 = gtsam.Pose3(K.fk(q))
    Jb = K.body_jacobian(q)
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        col = (P0.localCoordinates(gtsam.Pose3(K.fk(q + dq)))
               - P0.localCoordinates(gtsam.Pose3(K.fk(q - dq)))) / (2 * h)
        np.testing.assert_allclose(Jb[:, i], col, atol=1e-4)


# --------------------------------------------------------------------------- inverse kinematics
def test_ik_round_trip():
    rng = np.random.default_rng(9)
    for q in _random_q(rng, 25):
        q0 = np.clip(q + rng.normal(0.0, 0.1, 7), Q_MIN, Q_MAX)
        T = K.fk(q)
        qs, ok, pos_err, rot_err = K.ik(T, q0)
        assert ok
        assert pos_err < 0.1 and rot_err < 1e-4
        assert np.all(qs >= Q_MIN) and np.all(qs <= Q_MAX)
        # the reported errors are the true ones
        Ts = K.fk(qs)
        assert np.linalg.norm(Ts[:3, 3] - T[:3, 3]) < 0.1
        assert np.linalg.norm(Rotation.from_matrix(T[:3, :3].T @ Ts[:3, :3]).as_rotvec()) < 1e-4


def test_ik_deterministic():
    rng = np.random.default_rng(10)
    q = _random_q(rng, 1, margin=0.2)[0]
    T = K.fk(q)
    q0 = K.Q_READY.copy()
    a = K.ik(T, q0)
    b = K.ik(T, q0)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:] == b[1:]


def test_ik_unreachable():
    T = K.fk(K.Q_READY)
    T[:3, 3] = [1500.0, 0.0, 300.0]  # the Panda reaches ~855 mm from the shoulder
    q, ok, pos_err, _ = K.ik(T, K.Q_READY, n_restarts=2, max_iter=100)
    assert not ok
    assert pos_err > 400.0
    assert np.all(q >= Q_MIN) and np.all(q <= Q_MAX)


# --------------------------------------------------------------------------- covariance
def test_flange_covariance_symmetric_psd_and_scaling():
    rng = np.random.default_rng(11)
    for q in list(_random_q(rng, 3)) + [np.zeros(7)]:
        S1 = K.flange_pose_covariance(q, 1e-3)
        assert S1.shape == (6, 6)
        np.testing.assert_allclose(S1, S1.T, atol=0)
        assert np.linalg.eigvalsh(S1).min() > -1e-12 * np.abs(S1).max()
        S2 = K.flange_pose_covariance(q, 2e-3)
        np.testing.assert_allclose(S2, 4.0 * S1, rtol=1e-12, atol=1e-18)
        sig = np.array([1, 2, 3, 4, 5, 6, 7]) * 1e-4
        np.testing.assert_allclose(K.flange_pose_covariance(q, 3 * sig),
                                   9 * K.flange_pose_covariance(q, sig), rtol=1e-12, atol=1e-18)


def test_flange_covariance_monte_carlo_body_frame():
    """Joint noise pushed through fk: the body-frame spread matches J_b Sigma J_b^T."""
    rng = np.random.default_rng(12)
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.4, 1.8, -0.6])
    sigma = np.array([2, 1, 2, 1, 3, 2, 4]) * 1e-4
    n = 4000
    Q = q + rng.normal(size=(n, 7)) * sigma
    T0 = K.fk(q)
    T = K.fk(Q)
    xi = np.array([_body_delta(T0, Ti) for Ti in T])
    emp = np.cov(xi.T)
    pred = K.flange_pose_covariance(q, sigma)
    # compare standard deviations (rotation rad, translation mm) and correlations
    sd_emp, sd_pred = np.sqrt(np.diag(emp)), np.sqrt(np.diag(pred))
    np.testing.assert_allclose(sd_emp, sd_pred, rtol=0.06)
    corr_emp = emp / np.outer(sd_emp, sd_emp)
    corr_pred = pred / np.outer(sd_pred, sd_pred)
    np.testing.assert_allclose(corr_emp, corr_pred, atol=0.06)


def test_camera_covariance_is_adjoint_transform():
    rng = np.random.default_rng(13)
    q = _random_q(rng, 1)[0]
    T_fc = np.eye(4)
    T_fc[:3, :3] = Rotation.from_rotvec([0.4, 0.1, -0.7]).as_matrix()
    T_fc[:3, 3] = [40.0, 20.0, 60.0]
    h = 1e-6
    Tc0 = K.camera_pose(q, T_fc)
    Jc = np.empty((6, 7))
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        Jc[:, i] = (_body_delta(Tc0, K.camera_pose(q + dq, T_fc))
                    - _body_delta(Tc0, K.camera_pose(q - dq, T_fc))) / (2 * h)
    sigma = 1e-3
    expected = Jc @ Jc.T * sigma**2
    got = K.camera_pose_covariance(q, T_fc, sigma)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-12)


# --------------------------------------------------------------------------- trajectories
def _waypoints(rng: np.random.Generator, k: int) -> np.ndarray:
    W = _random_q(rng, k)
    W[1, 3] = Q_MAX[3]  # touch the limits exactly
    W[2, 5] = Q_MIN[5]
    return W


@pytest.mark.parametrize("method", ["minjerk", "pchip"])
def test_smooth_trajectory_through_waypoints_within_limits(method):
    rng = np.random.default_rng(14)
    W = _waypoints(rng, 5)
    m = 10
    traj = K.smooth_trajectory(W, (len(W) - 1) * m + 1, method=method)
    assert traj.shape == (41, 7)
    np.testing.assert_allclose(traj[::m], W, atol=1e-12)  # waypoint i at frame i*m
    assert np.all(traj >= Q_MIN) and np.all(traj <= Q_MAX)
    # each joint moves monotonically between consecutive waypoints (no overshoot)
    for i in range(len(W) - 1):
        seg = traj[i * m:(i + 1) * m + 1]
        lo = np.minimum(W[i], W[i + 1])
        hi = np.maximum(W[i], W[i + 1])
        assert np.all(seg >= lo - 1e-12) and np.all(seg <= hi + 1e-12)


def test_smooth_trajectory_minjerk_profile():
    """Rest-to-rest minimum jerk: peak speed 1.875 * delta / duration, zero speed at ends."""
    W = np.stack([K.Q_READY, K.Q_READY + np.array([0.5, 0.2, -0.3, 0.4, 0.1, -0.2, 0.6])])
    n = 201
    traj = K.smooth_trajectory(W, n)
    v = np.diff(traj, axis=0) * (n - 1)  # per unit time over the segment
    np.testing.assert_allclose(np.abs(v).max(axis=0), 1.875 * np.abs(W[1] - W[0]), rtol=1e-3)
    assert np.abs(v[0]).max() < 1e-3 and np.abs(v[-1]).max() < 1e-3
    # midpoint is the mean of the two waypoints (s(1/2) = 1/2)
    np.testing.assert_allclose(traj[100], W.mean(axis=0), atol=1e-12)


def test_smooth_trajectory_distance_timing_and_errors():
    rng = np.random.default_rng(15)
    W = _waypoints(rng, 4)
    traj = K.smooth_trajectory(W, 57, timing="distance")
    assert traj.shape == (57, 7)
    np.testing.assert_allclose(traj[0], W[0])
    np.testing.assert_allclose(traj[-1], W[-1])
    for w in W:  # every waypoint is one of the frames
        assert np.min(np.abs(traj - w).max(axis=1)) < 1e-12
    assert np.all(traj >= Q_MIN) and np.all(traj <= Q_MAX)
    with pytest.raises(ValueError):
        K.smooth_trajectory(W, 3)
    bad = W.copy()
    bad[0, 3] = 0.5  # joint 4 must be negative
    with pytest.raises(ValueError):
        K.smooth_trajectory(bad, 20)
    np.testing.assert_allclose(K.smooth_trajectory(W[:1], 5), np.repeat(W[:1], 5, axis=0))


def test_module_imports_only_numpy_scipy_and_the_geometry_layer():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(K))
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            modules.add(node.module)
    roots = {m.split(".")[0] for m in modules}
    assert roots <= {"__future__", "collections", "typing", "numpy", "scipy", "evaluation"}, roots
    assert {m for m in modules if m.startswith("evaluation")} == {"evaluation.geometry.transforms"}
