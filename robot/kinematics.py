"""Kinematics of a Franka Emika Panda arm (millimetres and radians).

Used by ``datagen`` to generate robot scan sequences (a camera on the flange, through
``robot.scan``) and by ``slam`` to turn recorded joint angles into camera-pose factors.
This module imports only numpy, scipy and ``evaluation.geometry``, so that both packages
can use it without importing each other.

Model:

Franka's published parameters in the *modified* (Craig) Denavit-Hartenberg
convention. Row ``i`` of :data:`PANDA_DH` gives ``(a_i, d_i, alpha_i)`` and the frame of
joint ``i`` is obtained from the previous one by::

    T_{i-1,i} = RotX(alpha_i) @ TransX(a_i) @ RotZ(theta_i) @ TransZ(d_i)

with ``theta_i = q_i`` for the seven joints and ``theta = 0`` for the flange (row 8).
Frame ``i`` (``i = 1..7``) has its z axis on the axis of joint ``i`` and its origin on
that axis; frame 8 is the flange. Lengths are converted from Franka's metres to mm.

Conventions:

- ``q``: joint angles in rad, shape ``(7,)`` or batched ``(..., 7)``.
- Poses: homogeneous ``(4, 4)`` matrices, translation in mm, mapping the child frame to
  the parent frame (``T_base_flange @ x_flange = x_base``).
- :func:`jacobian` is the *geometric* Jacobian, rows ``[angular (3); linear (3)]``,
  both expressed in the base frame, the linear part being the velocity of the flange
  origin (mm/rad).
- :func:`body_jacobian` uses gtsam's ``Pose3`` tangent convention: rows
  ``[omega (3); v (3)]`` in the flange (body) frame, so that to first order
  ``T(q + dq) = T(q) @ Exp(J_b @ dq)``; rotation in rad, translation in mm.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Rotation

from evaluation.geometry.transforms import inv_T

__all__ = [
    "N_JOINTS",
    "PANDA_DH",
    "Q_MAX",
    "Q_MIN",
    "Q_READY",
    "ROBOT_NAME",
    "adjoint",
    "body_jacobian",
    "camera_pose",
    "camera_pose_covariance",
    "clamp_to_limits",
    "fk",
    "fk_all",
    "flange_pose_covariance",
    "ik",
    "jacobian",
    "pose_error",
    "smooth_trajectory",
    "within_limits",
]

ROBOT_NAME = "franka_emika_panda"
N_JOINTS = 7

#: Modified (Craig) DH table, one row per joint and the flange: (a [mm], d [mm], alpha [rad]).
PANDA_DH: np.ndarray = np.array(
    [
        [0.0, 333.0, 0.0],  # joint 1
        [0.0, 0.0, -np.pi / 2],  # joint 2
        [0.0, 316.0, np.pi / 2],  # joint 3
        [82.5, 0.0, np.pi / 2],  # joint 4
        [-82.5, 384.0, -np.pi / 2],  # joint 5
        [0.0, 0.0, np.pi / 2],  # joint 6
        [88.0, 0.0, np.pi / 2],  # joint 7
        [0.0, 107.0, 0.0],  # flange (theta = 0)
    ]
)
PANDA_DH.setflags(write=False)

#: Lower joint limits (rad), Franka's datasheet.
Q_MIN: np.ndarray = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
#: Upper joint limits (rad), Franka's datasheet.
Q_MAX: np.ndarray = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
#: Franka's "ready" pose (rad).
Q_READY: np.ndarray = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
for _a in (Q_MIN, Q_MAX, Q_READY):
    _a.setflags(write=False)


# --------------------------------------------------------------------------- helpers
def _as_q(q: np.ndarray | Sequence[float]) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (N_JOINTS,):
        raise ValueError(f"joint angles must have shape (..., 7), got {q.shape}")
    return q


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _rot_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of rotation matrices (..., 3, 3) -> (..., 3)."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    rv = Rotation.from_matrix(flat).as_rotvec()
    return rv.reshape(R.shape[:-2] + (3,))


def within_limits(q: np.ndarray, tol: float = 0.0) -> np.ndarray | bool:
    """Whether joint angles lie inside [Q_MIN - tol, Q_MAX + tol].

    Args:
        q: joint angles (rad), (7,) or (..., 7).
        tol: margin added to both limits, rad.

    Returns:
        A bool for a single (7,) ``q``, else a (...) bool array.
    """
    q = _as_q(q)
    ok = np.all((q >= Q_MIN - tol) & (q <= Q_MAX + tol), axis=-1)
    return bool(ok) if np.ndim(ok) == 0 else ok


def clamp_to_limits(q: np.ndarray) -> np.ndarray:
    """Clip joint angles (..., 7) rad to the joint limits."""
    return np.clip(_as_q(q), Q_MIN, Q_MAX)


# --------------------------------------------------------------------------- forward kinematics
def _dh_matrices(theta: np.ndarray) -> np.ndarray:
    """Modified-DH link transforms for theta (..., 8) -> (..., 8, 4, 4), mm."""
    a, d, alpha = PANDA_DH[:, 0], PANDA_DH[:, 1], PANDA_DH[:, 2]
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros(theta.shape + (4, 4))
    # RotX(alpha) TransX(a) RotZ(theta) TransZ(d)
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 3] = ct, -st, a
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st * ca, ct * ca, -sa, -sa * d
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = st * sa, ct * sa, ca, ca * d
    T[..., 3, 3] = 1.0
    return T


def fk_all(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Poses of the seven joint frames and the flange in the base frame.

    Args:
        q: joint angles (rad), shape (7,) or (..., 7).

    Returns:
        (..., 8, 4, 4): ``T_base_frame_i`` for i = 1..7 (z axis = joint axis) and the
        flange as the last entry; translations in mm.
    """
    q = _as_q(q)
    theta = np.concatenate([q, np.zeros(q.shape[:-1] + (1,))], axis=-1)
    links = _dh_matrices(theta)
    out = np.empty_like(links)
    acc = links[..., 0, :, :]
    out[..., 0, :, :] = acc
    for i in range(1, 8):
        acc = acc @ links[..., i, :, :]
        out[..., i, :, :] = acc
    return out


def fk(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Forward kinematics: ``T_base_flange``.

    Args:
        q: joint angles (rad), shape (7,) or batched (..., 7).

    Returns:
        (..., 4, 4) flange pose in the base frame, translation in mm.
    """
    return fk_all(q)[..., 7, :, :]


def camera_pose(q: np.ndarray | Sequence[float], T_flange_cam: np.ndarray) -> np.ndarray:
    """Camera pose in the base frame, ``T_base_cam = fk(q) @ T_flange_cam``.

    Args:
        q: joint angles (rad), (7,) or (..., 7).
        T_flange_cam: (4, 4) hand-eye transform (camera to flange), mm.

    Returns:
        (..., 4, 4) ``T_base_cam`` in mm.
    """
    return fk(q) @ np.asarray(T_flange_cam, dtype=float)


# --------------------------------------------------------------------------- Jacobians
def jacobian(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Geometric Jacobian of the flange, in the base frame.

    Column i is ``[z_i; z_i x (p_flange - o_i)]`` with z_i, o_i the axis and origin of
    joint frame i.

    Args:
        q: joint angles (rad), (7,) or (..., 7).

    Returns:
        (..., 6, 7): rows 0-2 angular velocity (rad/rad, base frame), rows 3-5 linear
        velocity of the flange origin (mm/rad, base frame).
    """
    frames = fk_all(q)
    z = frames[..., :7, :3, 2]  # (..., 7, 3)
    o = frames[..., :7, :3, 3]
    p = frames[..., 7:8, :3, 3]
    lin = np.cross(z, p - o)
    return np.concatenate([np.swapaxes(z, -1, -2), np.swapaxes(lin, -1, -2)], axis=-2)


def body_jacobian(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Jacobian of the flange pose in gtsam ``Pose3`` tangent coordinates.

    To first order ``fk(q + dq) = fk(q) @ Exp(J_b @ dq)`` with ``Exp`` the Pose3
    exponential map of a twist ``[omega; v]`` in the flange (body) frame. Since the
    geometric Jacobian uses the flange origin as reference point, the conversion is the
    adjoint of the pure rotation: ``J_b = blockdiag(R^T, R^T) @ J``.

    Args:
        q: joint angles (rad), (7,) or (..., 7).

    Returns:
        (..., 6, 7): rows ``[omega (rad/rad); v (mm/rad)]`` in the flange frame.
    """
    J = jacobian(q)
    Rt = np.swapaxes(fk(q)[..., :3, :3], -1, -2)
    return np.concatenate([Rt @ J[..., :3, :], Rt @ J[..., 3:, :]], axis=-2)


def adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint of a pose in gtsam's ``[omega; v]`` ordering: ``[[R, 0], [t^ R, R]]``.

    Args:
        T: (..., 4, 4) pose ``T_a_b``, t in mm.

    Returns:
        (..., 6, 6) matrices mapping a body twist of frame b to frame a.
    """
    T = np.asarray(T, dtype=float)
    R, t = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros(T.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., 3:, :3] = _skew(t) @ R
    return out


# --------------------------------------------------------------------------- covariance
def _joint_cov(joint_sigma_rad: float | np.ndarray) -> np.ndarray:
    s = np.asarray(joint_sigma_rad, dtype=float)
    if s.ndim == 0:
        s = np.full(N_JOINTS, float(s))
    if s.shape != (N_JOINTS,):
        raise ValueError(f"joint_sigma_rad must be a float or shape (7,), got {s.shape}")
    if np.any(s < 0):
        raise ValueError("joint standard deviations must be non-negative")
    return np.diag(s**2)


def flange_pose_covariance(
    q: np.ndarray | Sequence[float], joint_sigma_rad: float | np.ndarray
) -> np.ndarray:
    """First-order covariance of the flange pose from independent joint noise.

    ``Sigma = J_b diag(sigma^2) J_b^T`` with ``J_b`` the :func:`body_jacobian`, i.e. in
    gtsam's Pose3 tangent space: order ``[rotation (rad); translation (mm)]``, expressed
    in the flange (body) frame, so it can be given directly to
    ``gtsam.noiseModel.Gaussian.Covariance`` for a factor on ``T_base_flange``.

    Args:
        q: joint angles (rad), (7,).
        joint_sigma_rad: joint standard deviation(s) in rad, float or (7,).

    Returns:
        (6, 6) covariance; units rad^2, rad*mm, mm^2. Symmetric PSD (rank <= 6, lower
        at singular configurations).

    Raises:
        ValueError: ``q`` is not (7,), or ``joint_sigma_rad`` has a bad shape or a negative
            value.
    """
    Jb = body_jacobian(_as_q(q).reshape(N_JOINTS))
    S = Jb @ _joint_cov(joint_sigma_rad) @ Jb.T
    return 0.5 * (S + S.T)


def camera_pose_covariance(
    q: np.ndarray | Sequence[float], T_flange_cam: np.ndarray, joint_sigma_rad: float | np.ndarray
) -> np.ndarray:
    """Covariance of ``T_base_cam = fk(q) @ T_flange_cam`` in the camera (body) frame.

    A flange body perturbation ``xi_f`` moves the camera by ``Ad(T_flange_cam^-1) xi_f``,
    so ``Sigma_cam = Ad Sigma_flange Ad^T``.

    Args:
        q: joint angles (rad), (7,).
        T_flange_cam: (4, 4) hand-eye transform (camera to flange), mm.
        joint_sigma_rad: joint standard deviation(s) in rad, float or (7,).

    Returns:
        (6, 6) covariance, same ordering and units as :func:`flange_pose_covariance`
        ([rotation rad; translation mm]).

    Raises:
        ValueError: as :func:`flange_pose_covariance`.
    """
    Ad = adjoint(inv_T(np.asarray(T_flange_cam, dtype=float)))
    S = Ad @ flange_pose_covariance(q, joint_sigma_rad) @ Ad.T
    return 0.5 * (S + S.T)


# --------------------------------------------------------------------------- inverse kinematics
def pose_error(T_target: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Position and rotation errors between two poses.

    Args:
        T_target: (4, 4) target pose, mm.
        T: (4, 4) pose, mm.

    Returns:
        ``(pos_err, rot_err)``: distance of the translations, mm, and angle of the relative
        rotation, rad in [0, pi].
    """
    T_target = np.asarray(T_target, dtype=float)
    T = np.asarray(T, dtype=float)
    pos = float(np.linalg.norm(T_target[:3, 3] - T[:3, 3]))
    rot = float(np.linalg.norm(_rot_log(T_target[:3, :3].T @ T[:3, :3])))
    return pos, rot


def _spatial_error(T_target: np.ndarray, T: np.ndarray) -> np.ndarray:
    """[rotation vector of R_t R^T (rad, base frame); p_t - p (mm)], shape (6,)."""
    e = np.empty(6)
    e[:3] = _rot_log(T_target[:3, :3] @ T[:3, :3].T)
    e[3:] = T_target[:3, 3] - T[:3, 3]
    return e


def _ik_from_seed(
    T_target: np.ndarray,
    q: np.ndarray,
    *,
    max_iter: int,
    pos_tol: float,
    rot_tol: float,
    damping: float,
    max_step: float,
    rot_weight: float,
) -> tuple[np.ndarray, float, float, float]:
    """One Levenberg-Marquardt run; returns (q, cost, pos_err_mm, rot_err_rad)."""
    W = np.array([rot_weight] * 3 + [1.0] * 3)
    q = clamp_to_limits(q)
    frames = fk_all(q)
    e = _spatial_error(T_target, frames[7])
    cost = float(np.sum((W * e) ** 2))
    lam = damping
    for _ in range(max_iter):
        pos_err, rot_err = float(np.linalg.norm(e[3:])), float(np.linalg.norm(e[:3]))
        if pos_err <= pos_tol and rot_err <= rot_tol:
            break
        z = frames[:7, :3, 2]
        o = frames[:7, :3, 3]
        J = np.vstack([z.T, np.cross(z, frames[7, :3, 3] - o).T])  # (6, 7)
        Jw = W[:, None] * J
        A = Jw.T @ Jw + lam**2 * np.eye(N_JOINTS)
        dq = np.linalg.solve(A, Jw.T @ (W * e))
        m = float(np.max(np.abs(dq)))
        if m > max_step:
            dq *= max_step / m
        q_new = clamp_to_limits(q + dq)
        frames_new = fk_all(q_new)
        e_new = _spatial_error(T_target, frames_new[7])
        cost_new = float(np.sum((W * e_new) ** 2))
        if cost_new < cost:
            q, frames, e, cost = q_new, frames_new, e_new, cost_new
            lam = max(lam / 3.0, 1e-2)  # floor keeps A well conditioned
        else:
            lam *= 4.0
            if lam > 1e7:  # no descent direction left (limit or local minimum)
                break
    pos_err, rot_err = pose_error(T_target, frames[7])
    return q, cost, pos_err, rot_err


def ik(
    T_target: np.ndarray,
    q0: np.ndarray | Sequence[float],
    *,
    seeds: np.ndarray | None = None,
    n_restarts: int = 4,
    restart_seed: int = 0,
    max_iter: int = 200,
    pos_tol: float = 1e-3,
    rot_tol: float = 1e-6,
    damping: float = 1.0,
    max_step: float = 0.3,
    rot_weight: float = 100.0,
) -> tuple[np.ndarray, bool, float, float]:
    """Inverse kinematics of the flange by damped least squares (Levenberg-Marquardt).

    Each iteration solves ``(J_w^T J_w + lambda^2 I) dq = J_w^T e_w`` with ``e`` the
    spatial pose error ``[log(R_t R^T) (rad); p_t - p (mm)]`` and rotation rows weighted
    by ``rot_weight`` (mm per rad), limits the step to ``max_step`` rad per joint, clamps
    to the joint limits, accepts the step only if the weighted error decreases and
    adapts lambda (divided by 3 on success, times 4 on failure). Seeds are tried in order
    ``q0``, ``seeds``, then ``n_restarts`` uniform draws inside the limits from
    ``numpy.random.default_rng(restart_seed)``, stopping at the first that converges.
    The result is deterministic given the arguments.

    Args:
        T_target: (4, 4) target ``T_base_flange``, mm.
        q0: (7,) initial joint angles, rad.
        seeds: optional (M, 7) further seeds, rad.
        n_restarts: number of random restarts after the given seeds.
        restart_seed: seed of the restart generator.
        max_iter: iterations per seed.
        pos_tol: position tolerance, mm.
        rot_tol: rotation tolerance, rad.
        damping: initial damping lambda (units of the weighted error, ~mm).
        max_step: largest joint change per iteration, rad.
        rot_weight: weight of rotation errors, mm/rad.

    Returns:
        ``(q (7,) rad, converged, pos_err_mm, rot_err_rad)``: the best solution found
        (lowest weighted error) when no seed converges.

    Raises:
        ValueError: ``T_target`` is not (4, 4), or ``q0`` / ``seeds`` do not have 7 joints.
    """
    T_target = np.asarray(T_target, dtype=float)
    if T_target.shape != (4, 4):
        raise ValueError(f"T_target must be (4, 4), got {T_target.shape}")
    cands = [_as_q(q0).reshape(N_JOINTS)]
    if seeds is not None:
        cands.extend(_as_q(seeds).reshape(-1, N_JOINTS))
    if n_restarts > 0:
        rng = np.random.default_rng(restart_seed)
        cands.extend(rng.uniform(Q_MIN, Q_MAX, size=(n_restarts, N_JOINTS)))
    best: tuple[np.ndarray, float, float, float] | None = None
    for seed_q in cands:
        q, cost, pos_err, rot_err = _ik_from_seed(
            T_target, seed_q, max_iter=max_iter, pos_tol=pos_tol, rot_tol=rot_tol,
            damping=damping, max_step=max_step, rot_weight=rot_weight,
        )
        if pos_err <= pos_tol and rot_err <= rot_tol:
            return q, True, pos_err, rot_err
        if best is None or cost < best[1]:
            best = (q, cost, pos_err, rot_err)
    assert best is not None
    return best[0], False, best[2], best[3]


# --------------------------------------------------------------------------- trajectories
def _knot_frames(q_waypoints: np.ndarray, n_frames: int, timing: str) -> np.ndarray:
    """Frame index of each waypoint: strictly increasing, first 0, last n_frames - 1."""
    K = len(q_waypoints)
    if timing == "uniform":
        frac = np.linspace(0.0, 1.0, K)
    elif timing == "distance":
        seg = np.max(np.abs(np.diff(q_waypoints, axis=0)), axis=1)
        total = float(seg.sum())
        frac = (np.linspace(0.0, 1.0, K) if total <= 0
                else np.concatenate([[0.0], np.cumsum(seg)]) / total)
    else:
        raise ValueError(f"timing must be 'uniform' or 'distance', got {timing!r}")
    idx = np.rint(frac * (n_frames - 1)).astype(int)
    for i in range(1, K):  # keep at least one frame per segment, in range
        idx[i] = max(idx[i], idx[i - 1] + 1)
    for i in range(K - 1, -1, -1):
        idx[i] = min(idx[i], n_frames - K + i)
    return idx


def smooth_trajectory(
    q_waypoints: np.ndarray,
    n_frames: int,
    *,
    method: str = "minjerk",
    timing: str = "uniform",
) -> np.ndarray:
    """Smooth joint-space trajectory through waypoints, sampled at ``n_frames`` frames.

    Every waypoint is hit exactly at one frame (the first at frame 0, the last at frame
    ``n_frames - 1``). Between two waypoints each joint moves monotonically, so the
    trajectory stays inside the box spanned by consecutive waypoints and hence inside
    the joint limits.

    Args:
        q_waypoints: (K, 7) waypoints, rad, inside the joint limits.
        n_frames: number of output frames, >= K.
        method: ``"minjerk"``: rest-to-rest minimum-jerk profile
            ``s = 10 t^3 - 15 t^4 + 6 t^5`` on each segment (zero velocity and
            acceleration at every waypoint); ``"pchip"``: a monotone piecewise cubic
            (C1) through all waypoints without stopping.
        timing: ``"uniform"``: equal frame counts per segment; ``"distance"``: frame
            counts proportional to the largest joint motion of each segment.

    Returns:
        (n_frames, 7) joint angles, rad.

    Raises:
        ValueError: ``q_waypoints`` is not (K, 7) with K >= 1 or leaves the joint limits,
            ``n_frames`` < K, or ``method`` / ``timing`` is unknown.
    """
    qw = np.asarray(q_waypoints, dtype=float)
    if qw.ndim != 2 or qw.shape[1] != N_JOINTS or len(qw) == 0:
        raise ValueError(f"q_waypoints must have shape (K, 7), got {qw.shape}")
    K = len(qw)
    if n_frames < K:
        raise ValueError(f"n_frames ({n_frames}) must be at least the number of waypoints ({K})")
    if not np.all(within_limits(qw, tol=1e-9)):
        raise ValueError("waypoints must lie inside the joint limits")
    qw = clamp_to_limits(qw)
    if K == 1:
        return np.repeat(qw, n_frames, axis=0)
    idx = _knot_frames(qw, n_frames, timing)
    frames = np.arange(n_frames)
    if method == "pchip":
        out = PchipInterpolator(idx.astype(float), qw, axis=0)(frames.astype(float))
        out[idx] = qw
    elif method == "minjerk":
        seg = np.clip(np.searchsorted(idx, frames, side="right") - 1, 0, K - 2)
        t = (frames - idx[seg]) / (idx[seg + 1] - idx[seg])
        s = t**3 * (10.0 - 15.0 * t + 6.0 * t**2)
        out = qw[seg] + s[:, None] * (qw[seg + 1] - qw[seg])
    else:
        raise ValueError(f"method must be 'minjerk' or 'pchip', got {method!r}")
    return clamp_to_limits(out)
