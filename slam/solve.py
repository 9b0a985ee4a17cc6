"""Refine one sequence in memory: association, graph, solver, refined poses.

The output pose of a landmark (model to world, mm):

- ``pose`` / ``snap``: the SE(3) landmark.
- ``axis``: centre c = O_kc, axis a = (O_ka - O_kc) / |O_ka - O_kc|. The rotation about
  the axis is not in the graph. Continuous symmetry (any angle is equivalent): that of
  the single-view estimate whose axis (mapped to the world through its refined camera)
  is closest to a, turned by the smallest rotation that takes its axis onto a. Cyclic
  C_n symmetry (angles equivalent modulo 2 pi / n): the circular mean of n x the angle
  about a of every estimate (each turned onto a the same way), divided by n.
  t = c - R centre_model.
- ``point``: centre from O_kc, rotation from the first estimate.

World = robot base: every refined pose is expressed relative to the refined B.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from evaluation.bop import ModelInfo
from evaluation.geometry.transforms import axis_angle_to_matrix, inv_T, make_T

from . import graph as G
from .association import Landmark, Observation, associate
from .config import SlamConfig
from .forms import ObjectForm, form_from_uncertainty, object_form
from .types import Frame, PoseMeasurement


@dataclass(frozen=True)
class LandmarkResult:
    """A refined object instance.

    Attributes:
        index: landmark index.
        obj_id: object id.
        form: the object's factor form.
        R: (3, 3) model-to-world rotation.
        t: (3,) model-to-world translation, mm.
        axis: (3,) world axis (R @ form.axis).
        frames: frame indices where it was observed.
        score: sum of its measurements' scores divided by the number of frames of the
            sequence.
    """

    index: int
    obj_id: int
    form: ObjectForm
    R: np.ndarray
    t: np.ndarray
    axis: np.ndarray
    frames: tuple[int, ...]
    score: float

    @property
    def n_obs(self) -> int:
        """Number of observations (one per frame in ``frames``)."""
        return len(self.frames)


@dataclass
class SequenceResult:
    """Refinement of one sequence.

    Attributes:
        mode: the solver, ``isam2`` or ``batch``.
        landmarks: the refined object instances.
        cameras: (F, 4, 4) refined camera-to-world poses, mm.
        observations: per frame, the associated measurements.
        frame_times: (F,) refinement seconds per frame (iSAM2: association, factors and
            its update, the last frame also the final updates; batch: the total / F).
        update_times: iSAM2 only, (F,) seconds of each ``ISAM2.update`` (without the
            final updates); empty for batch.
        solve_time: wall seconds of the whole refinement.
        online: iSAM2 only, landmark -> [(frame, R (3, 3), t (3,) mm)], its world pose
            right after that frame's update.
        skipped: measurements left out (score, no valid axis).
        dropped: duplicate measurements.
    """

    mode: str
    landmarks: list[LandmarkResult]
    cameras: np.ndarray
    observations: list[list[Observation]]
    frame_times: np.ndarray
    update_times: np.ndarray
    solve_time: float
    online: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = field(default_factory=dict)
    skipped: int = 0
    dropped: int = 0


def resolve_forms(infos: dict[int, ModelInfo], frames: list[Frame], cfg: SlamConfig) -> dict[int, ObjectForm]:
    """Factor form per object id of the measurements.

    Args:
        infos: models_info per object id.
        frames: the sequence (its measurements' object ids and, optionally, valid axes).
        cfg: the configuration (``objects``: form choice and the uncertainty pattern).

    Returns:
        ``{obj_id: ObjectForm}``.

    Raises:
        KeyError: an object id without models_info.
    """
    s = cfg.symmetry
    valid_axes: dict[int, list[np.ndarray]] = {}  # obj_id -> valid axes of its measurements that have them
    for f in frames:
        for d in f.measurements:
            va = valid_axes.setdefault(d.obj_id, [])
            if d.valid_axes is not None:
                va.append(d.valid_axes)
    forms = {}
    for i in sorted(valid_axes):
        if i not in infos:
            raise KeyError(f"object id {i} has no entry in models_info.json (ids: {sorted(infos)})")
        form = object_form(infos[i], discrete=s.discrete, axis_point=s.axis_point)
        if s.from_uncertainty and form.kind == "pose" and valid_axes[i]:
            form = form_from_uncertainty(infos[i], np.array(valid_axes[i]), s.uncertainty_fraction,
                                         s.axis_point) or form
        forms[i] = form
    return forms


def observations_by_landmark(observations: list[list[Observation]]) -> dict[int, list[Observation]]:
    """Landmark index -> its observations in frame order, from per-frame observations."""
    out: dict[int, list[Observation]] = {}
    for obs in observations:
        for o in obs:
            out.setdefault(o.landmark, []).append(o)
    return out


def _keep(d: PoseMeasurement, cfg: SlamConfig) -> bool:
    if d.score < cfg.objects.min_score:
        return False
    return not (cfg.objects.drop_no_valid_axis and not np.isfinite(d.sigma_norm))


def _align(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector u onto unit vector v."""
    c = np.cross(u, v)
    s, d = float(np.linalg.norm(c)), float(np.dot(u, v))
    if s < 1e-12:
        if d > 0:
            return np.eye(3)
        p = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])  # half turn about any perpendicular
        p /= np.linalg.norm(p)
        return 2.0 * np.outer(p, p) - np.eye(3)
    return axis_angle_to_matrix(c, np.array([np.arctan2(s, d)]))[0]


def _point(values: gtsam.Values, key: int) -> np.ndarray:
    return np.asarray(values.atPoint3(key), float)


def landmark_pose(values: gtsam.Values, lm: Landmark, obs: list[Observation], T_wc: dict[int, np.ndarray],
                  T_bw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A landmark's world pose from solver values.

    Args:
        values: the solver's values.
        lm: the landmark.
        obs: its observations.
        T_wc: refined (4, 4) camera poses by frame index, mm.
        T_bw: (4, 4) inverse of the refined base pose, mm.

    Returns:
        R (3, 3), t (3,) mm and the world axis (3,).
    """
    f = lm.form
    if f.kind in ("pose", "snap"):
        T = T_bw @ G.matrix(values.atPose3(G.pose_key(lm.index)))
        return T[:3, :3], T[:3, 3], T[:3, :3] @ f.axis
    c = T_bw[:3, :3] @ _point(values, G.centre_key(lm.index)) + T_bw[:3, 3]
    Rws = [(T_wc[o.frame][:3, :3] @ o.R, o.sign) for o in obs]
    if f.kind == "point":
        R = Rws[0][0]
        return R, c - R @ f.centre, R @ f.axis
    q = T_bw[:3, :3] @ _point(values, G.axis_key(lm.index)) + T_bw[:3, 3]
    a = (q - c) / max(float(np.linalg.norm(q - c)), 1e-12)
    best = max((Rw for Rw, sign in Rws if sign > 0), key=lambda Rw: float(np.dot(Rw @ f.axis, a)))
    R = _align(best @ f.axis, a) @ best
    if f.order > 1:  # C_n: circular mean of n x (angle about the axis) over every view
        ang = [float(Rotation.from_matrix(R.T @ _align(Rw @ f.axis, a) @ Rw).as_rotvec() @ f.axis)
               for Rw, sign in Rws if sign > 0]
        z = np.mean(np.exp(1j * f.order * np.array(ang)))
        R = R @ Rotation.from_rotvec(f.axis * np.angle(z) / f.order).as_matrix()
    return R, c - R @ f.centre, a


def _online_pose(isam: gtsam.ISAM2, lm: Landmark, o: Observation, T_bw: np.ndarray, T_wc: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """World pose of a landmark from iSAM2's current estimate (rotation about a free
    axis from this observation). T_bw: inverse of the estimated base; T_wc: the
    estimated camera of the observation's frame, in the world."""
    f = lm.form
    if f.kind in ("pose", "snap"):
        T = T_bw @ G.matrix(isam.calculateEstimatePose3(G.pose_key(lm.index)))
        return T[:3, :3], T[:3, 3]
    Rw = T_wc[:3, :3] @ o.R
    c = T_bw[:3, :3] @ np.asarray(isam.calculateEstimatePoint3(G.centre_key(lm.index))) + T_bw[:3, 3]
    if f.kind == "axis":
        q = T_bw[:3, :3] @ np.asarray(isam.calculateEstimatePoint3(G.axis_key(lm.index))) + T_bw[:3, 3]
        a = (q - c) / max(float(np.linalg.norm(q - c)), 1e-12)
        Rw = _align(Rw @ f.axis, o.sign * a) @ Rw
    return Rw, c - Rw @ f.centre


def refine_sequence(frames: list[Frame], forms: dict[int, ObjectForm], cfg: SlamConfig,
                    progress: Callable[[int], None] | None = None, track_online: bool = True) -> SequenceResult:
    """Refine the object poses of one sequence (see the module docstring).

    Args:
        frames: the sequence, in time order.
        forms: object id -> factor form (resolve_forms).
        cfg: slam configuration (solver.mode picks iSAM2 or batch).
        progress: called with 1 after each frame.
        track_online: iSAM2 only, record every observed landmark's pose after each update.
    """
    if not frames:
        raise ValueError("a sequence needs at least one frame")
    mode = cfg.solver.mode
    landmarks: list[Landmark] = []
    per_frame: list[list[Observation]] = []
    skipped = dropped = 0
    graph, values = G.base_graph(cfg)
    isam = G.Isam2(cfg) if mode == "isam2" else None
    times = np.zeros(len(frames))
    upd = np.zeros(len(frames) if isam is not None else 0)
    online: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = {}
    t_total = time.perf_counter()
    for i, fr in enumerate(frames):
        dets = [d if np.isfinite(d.sigma_norm) else replace(d, sigma_norm=cfg.objects.default_sigma_norm)
                for d in fr.measurements if _keep(d, cfg)]
        skipped += len(fr.measurements) - len(dets)
        t0 = time.perf_counter()
        obs, n_dup = associate(landmarks, i, fr.T_wc, dets, forms, cfg.association.gate,
                               cfg.objects.range_ratio)
        g, v = G.frame_graph(i, fr.T_wc, fr.cov, obs, landmarks, cfg, frames[i - 1].T_wc if i else None)
        dropped += n_dup
        per_frame.append(obs)
        if isam is not None:
            if i == 0:
                g.push_back(graph)
                v.insert(values)
            t_front = time.perf_counter() - t0
            upd[i] = isam.update(g, v)
            times[i] = t_front + upd[i]
            if track_online and obs:
                T_bw = inv_T(G.matrix(isam.isam.calculateEstimatePose3(G.B_KEY)))
                T_wc = T_bw @ G.matrix(isam.isam.calculateEstimatePose3(G.camera_key(i)))
                for o in obs:
                    online.setdefault(o.landmark, []).append(
                        (i, *_online_pose(isam.isam, landmarks[o.landmark], o, T_bw, T_wc)))
        else:
            graph.push_back(g)
            values.insert(v)
            times[i] = time.perf_counter() - t0
        if progress is not None:
            progress(1)
    if isam is not None:
        times[-1] += isam.finish()
        est = isam.estimate()
    else:
        t0 = time.perf_counter()
        est = G.solve_batch(graph, values, cfg)
        times += (time.perf_counter() - t0) / len(frames)
    solve_time = time.perf_counter() - t_total
    T_bw = inv_T(G.matrix(est.atPose3(G.B_KEY)))
    cams = np.array([T_bw @ G.matrix(est.atPose3(G.camera_key(i))) for i in range(len(frames))])
    by_lm = observations_by_landmark(per_frame)
    results = []
    cam_by_frame = dict(enumerate(cams))
    for lm in landmarks:
        R, t, a = landmark_pose(est, lm, by_lm[lm.index], cam_by_frame, T_bw)
        score = sum(o.score for o in by_lm[lm.index]) / len(frames)
        results.append(LandmarkResult(index=lm.index, obj_id=lm.obj_id, form=lm.form, R=R, t=t, axis=a,
                                      frames=tuple(lm.frames), score=score))
    return SequenceResult(mode=mode, landmarks=results, cameras=cams, observations=per_frame, frame_times=times,
                          update_times=upd, solve_time=solve_time, online=online, skipped=skipped, dropped=dropped)


def camera_frame_pose(res: SequenceResult, lm: LandmarkResult, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """A refined landmark mapped into the refined camera of ``frame``.

    Returns:
        R (3, 3) and t (3,) mm, model to camera.
    """
    T = inv_T(res.cameras[frame]) @ make_T(lm.R, lm.t)
    return T[:3, :3], T[:3, 3]
