"""The factor graph of PrimA6D++ (Sec. III-C) in gtsam, and its two solvers.

Variables (gtsam keys):

- ``B`` = b0: the robot base, SE(3), with a prior at the identity (world = base).
- ``C_t`` = c<t>: the camera at frame t, SE(3).
- ``O_k`` = o<k>: object landmark k, SE(3) (``pose`` and ``snap`` forms); or the two
  points ``O_kc`` = p<k> and ``O_ka`` = q<k> (Point3, ``axis`` form; ``point``: p only).

Factors:

- camera: ``BetweenFactorPose3(B, C_t, T_bc)`` with T_bc = FK(q_t) T_flange_cam and
  its covariance (body frame of the camera, [rot; trans]).
- chain (structural): ``BetweenFactorPose3(C_{t-1}, C_t)`` with the measured relative
  motion and sigma ``solver.chain_sigma`` (1e4 rad and mm): its information is < 1e-9
  of the camera factors', so it does not move the optimum, but it links consecutive
  cameras so that iSAM2's Bayes tree is a path and an update re-eliminates a few
  cliques instead of every camera's (each camera sees every landmark).
- object, SE(3): ``BetweenFactorPose3(C_t, O_k, T_cm)``, covariance
  ``weight * s * diag(sr^2 x3, st^2 x3)`` with s = ||sigma_valid||; with
  ``objects.range_ratio`` k > 1 the translation block is ``st^2 R^T (I + (k^2 - 1) l l^T) R``
  (l the unit line of sight to the object's centre in the camera, R the measured
  rotation: the factor's translation error is in the measured object frame), sigma k st
  along l.
- object, two-point: for the camera-frame centre p_c = R c + t (c centre) a
  ``BearingRangeFactor3D(C_t, O_kc)``: bearing and range with sigmas (sigma / r, sigma / r,
  k sigma), i.e. position noise sigma = sqrt(weight s) st across the line of sight and
  k sigma along it to first order; and for the offset d = R_wc R (s u a) (a axis, u unit,
  s = +-1 the side, R_wc the frame's measured camera rotation) a
  ``BetweenFactorPoint3(O_kc, O_ka, d)`` with isotropic sigma sqrt(weight s) u sr. The
  offset depends on the measured rotation only: a depth error moves both points alike,
  so the axis is not down-weighted where it lies along the line of sight (an object
  lying flat seen from above). The camera's rotation error (FK: 0.01-0.1 deg) is left out
  of this factor against sr (3 deg at s = 1); with C_t in it, iSAM2 found the system
  indeterminate for far-off poses of an untrained network (tens of km away). No factor
  involves a rotation about the axis, so it stays free.

Robust kernels (Huber, Cauchy) wrap every object factor. Solvers: batch
Levenberg-Marquardt, and iSAM2 with one update per frame followed by a few updates at
tight relinearization thresholds after the last frame (both converge to the same
optimum).
"""

from __future__ import annotations

import math
import time

import gtsam
import numpy as np

from evaluation.geometry.transforms import make_T
from robot import kinematics as kin

from .association import Landmark, Observation, world_pose
from .config import SlamConfig

B_KEY = gtsam.symbol("b", 0)


def camera_key(i: int) -> int:
    """Key of the camera at frame index ``i``."""
    return gtsam.symbol("c", i)


def pose_key(k: int) -> int:
    """Key of the SE(3) landmark ``k``."""
    return gtsam.symbol("o", k)


def centre_key(k: int) -> int:
    """Key of the centre point O_kc of landmark ``k``."""
    return gtsam.symbol("p", k)


def axis_key(k: int) -> int:
    """Key of the axis point O_ka of landmark ``k``."""
    return gtsam.symbol("q", k)


def pose3(T: np.ndarray) -> gtsam.Pose3:
    """gtsam Pose3 of a (4, 4) transform (mm)."""
    return gtsam.Pose3(gtsam.Rot3(np.asarray(T[:3, :3], float)), np.asarray(T[:3, 3], float))


def matrix(P: gtsam.Pose3) -> np.ndarray:
    """(4, 4) transform of a gtsam Pose3."""
    return np.asarray(P.matrix(), float)


# --------------------------------------------------------------------------- noise models
def camera_covariance(cfg: SlamConfig, joints: np.ndarray | None = None,
                      T_flange_cam: np.ndarray | None = None, mode: str | None = None) -> np.ndarray:
    """Covariance of a camera pose factor.

    Args:
        cfg: the configuration (``camera``: noise mode, joint sigma, floor and fixed
            sigmas).
        joints: (7,) joint angles, rad (needed by ``fk``).
        T_flange_cam: (4, 4) hand-eye transform, mm (needed by ``fk``).
        mode: ``fk`` (the joint noise propagated through the FK Jacobian plus the floor)
            or anything else for the fixed sigmas; default ``cfg.camera.noise``.

    Returns:
        (6, 6) covariance in the camera body frame, [rot rad; trans mm]; the fixed sigmas
        also when ``fk`` lacks joints or the hand-eye transform.
    """
    c = cfg.camera
    mode = mode or c.noise
    if mode == "fk" and joints is not None and T_flange_cam is not None:
        S = kin.camera_pose_covariance(joints, T_flange_cam, np.deg2rad(c.joint_sigma_deg))
        return S + np.diag(_six(np.deg2rad(c.floor_rot_deg), c.floor_trans_mm) ** 2)
    return np.diag(_six(np.deg2rad(c.rot_sigma_deg), c.trans_sigma_mm) ** 2)


def _six(rot: float, trans: float) -> np.ndarray:
    """Pose3 tangent vector [rot x3; trans x3]."""
    return np.array([rot, rot, rot, trans, trans, trans], float)


def _robust(model: gtsam.noiseModel.Base, cfg: SlamConfig) -> gtsam.noiseModel.Base:
    r = cfg.robust
    if r.kernel == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(r.k), model)
    if r.kernel == "cauchy":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(r.k), model)
    return model


def object_sigmas(cfg: SlamConfig, sigma_norm: float) -> tuple[float, float]:
    """Sigmas of an object factor.

    Args:
        cfg: the configuration (``objects``: weight and base sigmas).
        sigma_norm: ||sigma_valid|| of the measurement (floored at 1e-6 so that no factor
            becomes a hard constraint).

    Returns:
        (rotation sigma rad, translation sigma mm).
    """
    o = cfg.objects
    f = math.sqrt(o.weight * max(float(sigma_norm), 1e-6))
    return f * np.deg2rad(o.rot_sigma_deg), f * o.trans_sigma_mm


# --------------------------------------------------------------------------- factors
def base_graph(cfg: SlamConfig) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The prior on B at the identity and B's initial value."""
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    p = cfg.base_prior
    sig = _six(np.deg2rad(p.rot_sigma_deg), p.trans_sigma_mm)
    g.add(gtsam.PriorFactorPose3(B_KEY, gtsam.Pose3(), gtsam.noiseModel.Diagonal.Sigmas(sig)))
    v.insert(B_KEY, gtsam.Pose3())
    return g, v


def _point_factor(ck: int, key: int, p: np.ndarray, sigma: float, range_sigma: float, cfg: SlamConfig
                  ) -> gtsam.NonlinearFactor:
    r = math.sqrt(float(p @ p))
    if r < 1e-6:
        raise ValueError("an object point at the camera centre has no bearing")
    model = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma / r, sigma / r, range_sigma]))
    return gtsam.BearingRangeFactor3D(ck, key, gtsam.Unit3(p / r), r, _robust(model, cfg))


def pose_covariance(R: np.ndarray, centre_cam: np.ndarray, sr: float, st: float, range_ratio: float) -> np.ndarray:
    """Covariance of an SE(3) object factor (see the module docstring).

    Args:
        R: (3, 3) measured model-to-camera rotation.
        centre_cam: (3,) the object's centre in the camera frame, mm.
        sr: rotation sigma, rad. st: translation sigma across the line of sight, mm.
        range_ratio: sigma along the line of sight / st (>= 1).

    Returns:
        (6, 6) covariance in the tangent space of the measured pose, [rot rad; trans mm].
    """
    cov = np.diag(_six(sr, st) ** 2)
    los = np.asarray(centre_cam, float) / np.linalg.norm(centre_cam)
    cov[3:, 3:] = st ** 2 * R.T @ (np.eye(3) + (range_ratio ** 2 - 1.0) * np.outer(los, los)) @ R
    return cov


def object_factors(obs: Observation, lm: Landmark, cfg: SlamConfig, R_wc: np.ndarray
                   ) -> list[gtsam.NonlinearFactor]:
    """The factors of one observation (see the module docstring); ``R_wc`` (3, 3) the
    measured camera-to-world rotation of its frame."""
    ck = camera_key(obs.frame)
    sr, st = object_sigmas(cfg, obs.sigma_norm)
    k = obs.range_ratio
    f = lm.form
    pc = obs.R @ f.centre + obs.t
    if f.kind in ("pose", "snap"):
        model = (gtsam.noiseModel.Diagonal.Sigmas(_six(sr, st)) if k == 1.0 else
                 gtsam.noiseModel.Gaussian.Covariance(pose_covariance(obs.R, pc, sr, st, k)))
        return [gtsam.BetweenFactorPose3(ck, pose_key(lm.index), pose3(make_T(obs.R, obs.t)), _robust(model, cfg))]
    out = [_point_factor(ck, centre_key(lm.index), pc, st, k * st, cfg)]
    if f.kind == "axis":
        d = R_wc @ obs.R @ (obs.sign * f.unit * f.axis)  # the measured offset, world frame
        out.append(gtsam.BetweenFactorPoint3(centre_key(lm.index), axis_key(lm.index), d,
                                             _robust(gtsam.noiseModel.Isotropic.Sigma(3, f.unit * sr), cfg)))
    return out


def landmark_initial(obs: Observation, lm: Landmark, T_wc: np.ndarray, values: gtsam.Values) -> None:
    """Insert the initial value(s) of a new landmark from its first observation."""
    R_w, t_w = world_pose(T_wc, obs.R, obs.t)
    f = lm.form
    if f.kind in ("pose", "snap"):
        values.insert(pose_key(lm.index), pose3(make_T(R_w, t_w)))
        return
    values.insert(centre_key(lm.index), R_w @ f.centre + t_w)
    if f.kind == "axis":
        values.insert(axis_key(lm.index), R_w @ (f.centre + obs.sign * f.unit * f.axis) + t_w)


def frame_graph(frame: int, T_wc: np.ndarray, cov: np.ndarray, observations: list[Observation],
                landmarks: list[Landmark], cfg: SlamConfig, T_prev: np.ndarray | None = None
                ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """New factors and variables of one frame: its camera factor, the structural chain
    factor to the previous camera (when ``T_prev`` is given and solver.chain_sigma > 0)
    and the object factors.

    Args:
        frame: frame index.
        T_wc: (4, 4) measured camera-to-world pose, mm.
        cov: (6, 6) its covariance, [rot rad; trans mm].
        observations: the frame's observations (from association.associate).
        landmarks: all landmarks, indexed by Observation.landmark.
        cfg: the configuration.
        T_prev: (4, 4) measured pose of the previous frame's camera (frame - 1), mm.

    Returns:
        The frame's factor graph and the initial values of its new variables.
    """
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    ck = camera_key(frame)
    g.add(gtsam.BetweenFactorPose3(B_KEY, ck, pose3(T_wc), gtsam.noiseModel.Gaussian.Covariance(cov)))
    v.insert(ck, pose3(T_wc))
    if T_prev is not None and cfg.solver.chain_sigma > 0:
        g.add(gtsam.BetweenFactorPose3(camera_key(frame - 1), ck, pose3(np.linalg.solve(T_prev, T_wc)),
                                       gtsam.noiseModel.Isotropic.Sigma(6, cfg.solver.chain_sigma)))
    for o in observations:
        lm = landmarks[o.landmark]
        for fac in object_factors(o, lm, cfg, T_wc[:3, :3]):
            g.add(fac)
        if o.new:
            landmark_initial(o, lm, T_wc, v)
    return g, v


# --------------------------------------------------------------------------- solvers
def solve_batch(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, cfg: SlamConfig) -> gtsam.Values:
    """Levenberg-Marquardt over the whole graph."""
    b = cfg.solver.batch
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(b.max_iterations)
    p.setRelativeErrorTol(b.relative_error_tol)
    p.setAbsoluteErrorTol(b.absolute_error_tol)
    return gtsam.LevenbergMarquardtOptimizer(graph, initial, p).optimize()


def _isam2_params(rot: float, trans: float, skip: int) -> gtsam.ISAM2Params:
    """iSAM2 parameters with relinearization thresholds rot (rad) and trans (mm)."""
    p = gtsam.ISAM2Params()
    th = gtsam.ISAM2ThresholdMap()
    for ch in "bco":  # Pose3 variables, tangent [rot; trans]
        th.insert((ch, _six(rot, trans)))
    for ch in "pq":  # Point3 variables
        th.insert((ch, np.full(3, trans)))
    p.setRelinearizeThreshold(th)
    p.relinearizeSkip = skip
    return p


class Isam2:
    """Incremental solver: one ``update`` per frame, ``finish`` after the last one.

    ``finish`` converges the last estimate: a fresh iSAM2 with thresholds
    ``final_scale`` times smaller takes over the whole graph at the current estimate
    (one full relinearization), followed by ``final_updates - 1`` forced updates.
    """

    def __init__(self, cfg: SlamConfig) -> None:
        c = cfg.solver.isam2
        self.rot, self.trans = np.deg2rad(c.relinearize_rot_deg), c.relinearize_trans_mm
        self.isam = gtsam.ISAM2(_isam2_params(self.rot, self.trans, c.relinearize_skip))
        self.final_updates = c.final_updates
        self.final_scale = c.final_scale

    def update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> float:
        """Add a frame's factors and variables.

        Returns:
            The update's wall time, s.
        """
        t0 = time.perf_counter()
        self.isam.update(graph, values)
        return time.perf_counter() - t0

    def finish(self) -> float:
        """Converge after the last frame (see the class docstring).

        Returns:
            The wall time, s.
        """
        t0 = time.perf_counter()
        if self.final_updates > 0:
            graph, est = self.isam.getFactorsUnsafe(), self.isam.calculateEstimate()
            s = self.final_scale
            self.isam = gtsam.ISAM2(_isam2_params(self.rot * s, self.trans * s, 1))
            self.isam.update(graph, est)
            for _ in range(self.final_updates - 1):
                self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), force_relinearize=True)
        return time.perf_counter() - t0

    def estimate(self) -> gtsam.Values:
        """The current estimate of every variable."""
        return self.isam.calculateEstimate()
