"""Simulated sequences for tests and benchmarks: controlled single-view noise,
outliers, symmetric flips, missed measurements and noisy joint readings.

A scene is either synthetic (a Panda scan over objects on a table, :func:`synthetic_scene`)
or the ground truth of an existing scan (:func:`scene_from_dataset`). Detections are the
true model-to-camera poses perturbed in the model (body) frame,
``R R(w), t + R v`` with ``[w; v] ~ N(0, s diag(sr^2 x3, st^2 x3))``, s = ||sigma_valid||
drawn per measurement, and with ``range_ratio`` k > 1 the component of ``R v`` along the
camera's line of sight to the object scaled by k (the noise the object factors assume
with ``objects.range_ratio`` k; a PnP pose's depth errs most); symmetric objects
are reported as a random symmetric equivalent T S; an outlier is turned by
``outlier_deg`` about a random axis and shifted by ``outlier_mm``. Joint readings get
N(0, joint_sigma) noise, so the camera poses from FK are off as a real robot's.
:func:`write_simulation` writes a BOP dataset (JSON only) with these joints, plus a
results CSV and its uncertainty sidecar, so that ``slam refine`` runs on it.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from evaluation import bop
from evaluation.geometry.primitive import SIGMA_O, keypoints_3d
from evaluation.geometry.transforms import axis_angle_to_matrix, inv_T, make_T
from robot import kinematics as kin
from robot.scan import hand_eye, plan_scan

from .config import SlamConfig
from .graph import camera_covariance
from .types import Frame, PoseMeasurement

#: Intrinsics of synthetic scenes (640 x 480).
K_DEFAULT = np.array([[572.4, 0.0, 320.0], [0.0, 573.6, 240.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SimConfig:
    """Noise of simulated measurements (mm, deg)."""

    rot_sigma_deg: float = 3.0  # per-axis rotation noise at s = 1
    trans_sigma_mm: float = 6.0  # per-axis translation noise at s = 1 (across the line of sight)
    range_ratio: float = 1.0  # translation noise along the line of sight / across it
    sigma_norm: tuple[float, float] = (0.5, 1.5)  # range of s = ||sigma_valid|| per measurement
    outlier_rate: float = 0.0
    outlier_deg: float = 30.0
    outlier_mm: float = 0.0
    flip_rate: float = 1.0  # probability that a symmetric object is reported as a random equivalent
    miss_rate: float = 0.0
    joint_sigma_deg: float = 0.0


@dataclass
class SimScene:
    """A simulated sequence.

    Attributes:
        joints_true: (F, 7) true joint angles, rad (None without a robot).
        joints_meas: (F, 7) measured (noisy) joint angles, rad (None without a robot).
        T_wc_true: (F, 4, 4) true camera-to-world poses, mm.
        T_flange_cam: (4, 4) hand-eye transform, mm (None without a robot).
        obj_ids: (n,) object id of each instance.
        T_wm: (n, 4, 4) true model-to-world poses, mm.
        frames: the measured input (FK of the noisy joints, measurements numbered by
            ``row`` 0, 1, ... over the sequence).
        truth: truth[f][j], the index of the instance that measurement j of frame f
            observes.
        outlier: outlier[f][j], whether that measurement is an outlier.
        K: (3, 3) intrinsic matrix, px.
    """

    joints_true: np.ndarray | None
    joints_meas: np.ndarray | None
    T_wc_true: np.ndarray
    T_flange_cam: np.ndarray | None
    obj_ids: np.ndarray
    T_wm: np.ndarray
    frames: list[Frame]
    truth: list[list[int]]
    outlier: list[list[bool]]
    K: np.ndarray


# --------------------------------------------------------------------------- objects
def _box_info(size: tuple[float, float, float], disc: np.ndarray | None = None,
              cont: tuple[bop.ContinuousSymmetry, ...] = ()) -> bop.ModelInfo:
    s = np.array(size, float)
    return bop.ModelInfo(diameter=float(np.linalg.norm(s)), min=-s / 2, size=s,
                         symmetries_discrete=np.zeros((0, 4, 4)) if disc is None else disc,
                         symmetries_continuous=cont)


def _rot_T(axis: tuple[float, float, float], deg: float) -> np.ndarray:
    return make_T(axis_angle_to_matrix(np.array(axis, float), np.array([np.deg2rad(deg)]))[0], np.zeros(3))


def synthetic_infos() -> dict[int, bop.ModelInfo]:
    """Six model infos (mm) covering every form: 1 continuous z (cap-like), 2 continuous z
    with equal ends (a flip), 3 four-fold about z, 4 D2 (half turns about x, y, z),
    5 and 6 asymmetric."""
    z = bop.ContinuousSymmetry(axis=np.array([0.0, 0.0, 1.0]), offset=np.zeros(3))
    return {
        1: _box_info((60, 60, 50), cont=(z,)),
        2: _box_info((40, 40, 90), disc=_rot_T((1, 0, 0), 180)[None], cont=(z,)),
        3: _box_info((72, 72, 34), disc=np.stack([_rot_T((0, 0, 1), a) for a in (90, 180, 270)])),
        4: _box_info((96, 52, 30), disc=np.stack([_rot_T(ax, 180) for ax in ((1, 0, 0), (0, 1, 0), (0, 0, 1))])),
        5: _box_info((86, 42, 54)),
        6: _box_info((64, 46, 34)),
    }


def model_points(info: bop.ModelInfo, n: int = 500) -> np.ndarray:
    """Surface points of a synthetic object, for ADD(-S).

    Args:
        info: the object's info (a cylinder for a continuous symmetry about z, else the
            box).
        n: the number of points asked for (about).

    Returns:
        (m, 3) points, mm.
    """
    rng = np.random.default_rng(0)
    h = info.size / 2
    if info.symmetries_continuous:
        ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        zs = np.linspace(-h[2], h[2], max(2, n // 48))
        a, zz = np.meshgrid(ang, zs)
        return np.stack([h[0] * np.cos(a).ravel(), h[0] * np.sin(a).ravel(), zz.ravel()], axis=1)
    p = rng.uniform(-1, 1, size=(n, 3))
    k = rng.integers(0, 3, n)
    p[np.arange(n), k] = np.sign(p[np.arange(n), k])
    return p * h


def place_objects(rng: np.random.Generator, obj_ids: list[int], infos: dict[int, bop.ModelInfo],
                  centre: np.ndarray, tilt_deg: float = 30.0) -> np.ndarray:
    """Poses of objects on a table disc: centres at least one diameter apart, random yaw
    and tilt.

    Args:
        rng: the random generator.
        obj_ids: object id of each instance.
        infos: model infos by object id.
        centre: (3,) centre of the disc, mm.
        tilt_deg: the largest tilt, deg.

    Returns:
        (n, 4, 4) model-to-world poses, mm.
    """
    dmax = max(infos[i].diameter for i in obj_ids)
    radius = max(150.0, 0.8 * dmax * math.sqrt(len(obj_ids)))
    out, pos = [], []
    for i in obj_ids:
        for _ in range(2000):
            r, a = radius * math.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
            p = centre + np.array([r * math.cos(a), r * math.sin(a), infos[i].size[2] / 2])
            if all(np.linalg.norm(p[:2] - q[:2]) >= dmax for q in pos):
                break
        pos.append(p)
        tilt = Rotation.from_rotvec(np.r_[rng.normal(size=2), 0.0] / np.sqrt(2) * np.deg2rad(tilt_deg) / 2)
        R = (tilt * Rotation.from_euler("z", rng.uniform(0, 2 * np.pi))).as_matrix()
        out.append(make_T(R, p - R @ (infos[i].min + infos[i].size / 2)))
    return np.array(out)


# --------------------------------------------------------------------------- measurements
def random_symmetry(rng: np.random.Generator, info: bop.ModelInfo) -> np.ndarray:
    """A random symmetry transform of a model.

    Returns:
        (4, 4) transform, mm (the identity when the model has no symmetry).
    """
    T = np.eye(4)
    if len(info.symmetries_discrete):
        k = int(rng.integers(0, len(info.symmetries_discrete) + 1))
        if k:
            T = info.symmetries_discrete[k - 1].copy()
    for s in info.symmetries_continuous:
        R = axis_angle_to_matrix(s.axis, np.array([rng.uniform(0, 2 * np.pi)]))[0]
        T = make_T(R, s.offset - R @ s.offset) @ T
    return T


def noisy_measurement(rng: np.random.Generator, T_cm: np.ndarray, info: bop.ModelInfo, obj_id: int,
                    sim: SimConfig, outlier: bool) -> PoseMeasurement:
    """A simulated single-view estimate of the true model-to-camera pose ``T_cm``."""
    s = float(rng.uniform(*sim.sigma_norm))
    if info.is_symmetric and rng.uniform() < sim.flip_rate:
        T_cm = T_cm @ random_symmetry(rng, info)
    w = rng.normal(size=3) * np.deg2rad(sim.rot_sigma_deg) * math.sqrt(s)
    v = rng.normal(size=3) * sim.trans_sigma_mm * math.sqrt(s)
    R = T_cm[:3, :3] @ Rotation.from_rotvec(w).as_matrix()
    d = T_cm[:3, :3] @ v
    los = T_cm[:3, 3] / np.linalg.norm(T_cm[:3, 3])
    t = T_cm[:3, 3] + d + (sim.range_ratio - 1.0) * float(d @ los) * los
    if outlier:
        ax = rng.normal(size=3)
        R = Rotation.from_rotvec(ax / np.linalg.norm(ax) * np.deg2rad(sim.outlier_deg)).as_matrix() @ R
        d = rng.normal(size=3)
        t = t + d / np.linalg.norm(d) * sim.outlier_mm
    # uncertainty pattern: symmetric objects have only the z primitive valid
    valid = np.array([not info.is_symmetric, not info.is_symmetric, True])
    return PoseMeasurement(obj_id=obj_id, R=R, t=t, score=float(rng.uniform(0.5, 1.0)), sigma_norm=s,
                     valid_axes=valid, row=-1)


def _measurements(rng: np.random.Generator, T_wc_true: np.ndarray, T_wm: np.ndarray, obj_ids: np.ndarray,
                infos: dict[int, bop.ModelInfo], sim: SimConfig
                ) -> tuple[list[list[PoseMeasurement]], list[list[int]], list[list[bool]]]:
    dets, truth, outl = [], [], []
    row = 0
    for T_wc in T_wc_true:
        T_cw = inv_T(T_wc)
        d, tr, ol = [], [], []
        for j, (oid, T) in enumerate(zip(obj_ids, T_wm)):
            if rng.uniform() < sim.miss_rate:
                continue
            is_out = bool(rng.uniform() < sim.outlier_rate)
            d.append(replace(noisy_measurement(rng, T_cw @ T, infos[int(oid)], int(oid), sim, is_out), row=row))
            row += 1
            tr.append(j)
            ol.append(is_out)
        dets.append(d)
        truth.append(tr)
        outl.append(ol)
    return dets, truth, outl


def _frames(T_wc_meas: np.ndarray, covs: list[np.ndarray], dets: list[list[PoseMeasurement]], im_ids: list[int]
            ) -> list[Frame]:
    return [Frame(im_id=im, T_wc=T, cov=c, measurements=tuple(d)) for im, T, c, d in zip(im_ids, T_wc_meas, covs, dets)]


def synthetic_scene(rng: np.random.Generator, n_objects: int, n_frames: int, sim: SimConfig | None = None,
                    cfg: SlamConfig | None = None, infos: dict[int, bop.ModelInfo] | None = None,
                    obj_ids: list[int] | None = None, table_centre: tuple[float, float] = (550.0, 0.0)
                    ) -> SimScene:
    """A synthetic Panda scan over ``n_objects`` instances (ids cycling through ``infos``,
    so more instances than ids repeat ids), with simulated measurements.

    The camera covariance of each frame follows ``cfg.camera`` (FK propagation of the
    joint noise by default)."""
    sim, cfg = sim or SimConfig(), cfg or SlamConfig()
    infos = infos or synthetic_infos()
    ids = obj_ids or [sorted(infos)[k % len(infos)] for k in range(n_objects)]
    centre = np.array([*table_centre, 0.0])
    T_fc = hand_eye()
    q = plan_scan(rng, centre + np.array([0.0, 0.0, 30.0]), n_frames, T_fc)
    q_meas = q + rng.normal(size=q.shape) * np.deg2rad(sim.joint_sigma_deg)
    T_true = kin.camera_pose(q, T_fc)
    T_meas = kin.camera_pose(q_meas, T_fc)
    T_wm = place_objects(rng, ids, infos, centre)
    dets, truth, outl = _measurements(rng, T_true, T_wm, np.array(ids), infos, sim)
    covs = [camera_covariance(cfg, qq, T_fc) for qq in q_meas]
    return SimScene(joints_true=q, joints_meas=q_meas, T_wc_true=T_true, T_flange_cam=T_fc, obj_ids=np.array(ids),
                    T_wm=T_wm, frames=_frames(T_meas, covs, dets, list(range(n_frames))), truth=truth,
                    outlier=outl, K=K_DEFAULT.copy())


def scene_from_dataset(rng: np.random.Generator, scene: str | Path, infos: dict[int, bop.ModelInfo],
                       sim: SimConfig | None = None, cfg: SlamConfig | None = None) -> SimScene:
    """Simulated measurements from the ground truth of a scan (scene_gt.json, and the
    cameras of scene_robot.json or else scene_camera.json). Instances are the GT entries
    of the first image (a static scene lists them in the same order in every image)."""
    sim, cfg = sim or SimConfig(), cfg or SlamConfig()
    scene = Path(scene)
    gt = bop.read_scene_gt(scene / "scene_gt.json")
    cams = bop.read_scene_camera(scene / "scene_camera.json")
    ims = sorted(gt)
    robot_path = scene / "scene_robot.json"
    q = q_meas = T_fc = None
    if robot_path.is_file():
        robot = bop.read_scene_robot(robot_path)
        missing = [i for i in ims if i not in robot.frames]
        if missing:
            raise bop.FormatError(robot_path, f"images.{missing[0]}", "missing (an image of scene_gt.json)")
        T_fc = make_T(robot.R_c2f, robot.t_c2f)
        q = np.array([robot.frames[i].joints for i in ims])
        q_meas = q + rng.normal(size=q.shape) * np.deg2rad(sim.joint_sigma_deg)
        T_true = np.array([make_T(robot.frames[i].R_f2b, robot.frames[i].t_f2b) for i in ims]) @ T_fc
        if q.shape[1] == kin.N_JOINTS:
            T_meas = kin.camera_pose(q_meas, T_fc)
            covs = [camera_covariance(cfg, qq, T_fc) for qq in q_meas]
        else:
            T_meas, covs = T_true, [camera_covariance(cfg, mode="fixed")] * len(ims)
    else:
        for i in ims:
            if cams[i].R_w2c is None:
                raise bop.FormatError(scene / "scene_camera.json", f"{i}.cam_R_w2c", "missing (needed without "
                                      "scene_robot.json)")
        T_true = np.array([inv_T(make_T(cams[i].R_w2c, cams[i].t_w2c)) for i in ims])
        T_meas = T_true
        covs = [camera_covariance(cfg, mode="fixed")] * len(ims)
    first = gt[ims[0]]
    ids = np.array([g.obj_id for g in first])
    for g in first:
        if g.obj_id not in infos:
            raise bop.FormatError(scene / "scene_gt.json", f"{ims[0]}.obj_id", f"object {g.obj_id} not in "
                                  "models_info.json")
    T_wm = np.array([T_true[0] @ make_T(g.R, g.t) for g in first])
    dets, truth, outl = _measurements(rng, T_true, T_wm, ids, infos, sim)
    return SimScene(joints_true=q, joints_meas=q_meas, T_wc_true=T_true, T_flange_cam=T_fc, obj_ids=ids, T_wm=T_wm,
                    frames=_frames(T_meas, covs, dets, ims), truth=truth, outlier=outl, K=cams[ims[0]].K)


# --------------------------------------------------------------------------- files
def _keypoints(det: PoseMeasurement, model_kp: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(3, 14, 2) px: the primitive keypoints ``model_kp`` (3, 14, 3) mm at the measurement's pose."""
    p = model_kp @ det.R.T + det.t
    uv = p @ K.T
    return uv[..., :2] / np.maximum(uv[..., 2:3], 1e-6)


def write_simulation(out: str | Path, scenes: list[SimScene], infos: dict[int, bop.ModelInfo], *,
                     split: str = "test", dataset: str = "sim", method: str = "sim",
                     models_src: str | Path | None = None, scene_ids: list[int] | None = None) -> Path:
    """Write simulated scenes as a BOP dataset under ``out`` and return the results path.

    Writes models/models_info.json (copying the PLYs and models_eval/ of ``models_src``,
    a dataset folder, when given), camera.json, SPLIT/SCENEID/{scene_robot.json (noisy
    joints), scene_camera.json (true cam_R_w2c / cam_t_w2c), scene_gt.json},
    test_targets_bop19.json and test_targets_bop24.json (every image) for test splits, and
    ``METHOD_DATASET-SPLIT.csv`` with its ``.uncertainty.json`` sidecar (scene ids
    ``scene_ids``, default 1..N).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if models_src is not None:
        for sub in ("models", "models_eval"):
            src = Path(models_src) / sub
            if src.is_dir():
                shutil.copytree(src, out / sub, dirs_exist_ok=True)
    bop.write_models_info(out / "models" / "models_info.json", infos)
    K = scenes[0].K
    bop.write_camera_json(out / "camera.json", bop.DatasetCamera(width=round(2 * K[0, 2]),
                                                                 height=round(2 * K[1, 2]), K=K))
    model_kp = {i: keypoints_3d(info.diameter) for i, info in infos.items()}
    ests: list[bop.Estimate] = []
    uncs: list[bop.Uncertainty] = []
    targets: list[bop.Target] = []
    images: list[tuple[int, int]] = []
    for s_idx, sc in zip(scene_ids or range(1, len(scenes) + 1), scenes):
        sdir = bop.scene_dir(out, split, s_idx)
        ims = [f.im_id for f in sc.frames]
        cams, gts = {}, {}
        # instances per object id (the same in every image)
        counts = [(int(o), int(n)) for o, n in zip(*np.unique(sc.obj_ids, return_counts=True))]
        for f, T_true in zip(sc.frames, sc.T_wc_true):
            T_cw = inv_T(T_true)
            T_cm = [T_cw @ T for T in sc.T_wm]
            cams[f.im_id] = bop.CameraInfo(K=sc.K, depth_scale=1.0, R_w2c=T_cw[:3, :3], t_w2c=T_cw[:3, 3])
            gts[f.im_id] = [bop.GtPose(obj_id=int(o), R=T[:3, :3], t=T[:3, 3]) for o, T in zip(sc.obj_ids, T_cm)]
            targets += [bop.Target(s_idx, f.im_id, o, n) for o, n in counts]
            images.append((s_idx, f.im_id))
            for d in f.measurements:
                ests.append(bop.Estimate(s_idx, f.im_id, d.obj_id, d.score, d.R, d.t, 0.01))
                valid = np.asarray(d.valid_axes if d.valid_axes is not None else np.ones(3, bool))
                sigma = np.where(valid, d.sigma_norm / math.sqrt(max(valid.sum(), 1)), 2 * SIGMA_O)
                uncs.append(bop.Uncertainty(s_idx, f.im_id, d.obj_id, sigma, valid, d.sigma_norm,
                                            _keypoints(d, model_kp[d.obj_id], sc.K)))
        bop.write_scene_camera(sdir / "scene_camera.json", cams)
        bop.write_scene_gt(sdir / "scene_gt.json", gts)
        if sc.joints_meas is not None and sc.T_flange_cam is not None:
            T_bf = kin.fk(sc.joints_meas)
            frames = {im: bop.RobotFrame(joints=q, R_f2b=T[:3, :3], t_f2b=T[:3, 3])
                      for im, q, T in zip(ims, sc.joints_meas, T_bf)}
            bop.write_scene_robot(sdir / "scene_robot.json", bop.RobotScene(
                robot=kin.ROBOT_NAME, R_c2f=sc.T_flange_cam[:3, :3], t_c2f=sc.T_flange_cam[:3, 3], frames=frames))
    if split.startswith("test"):
        bop.write_targets(bop.targets_path(out, split), targets)
        bop.write_targets_bop24(bop.targets_path(out, split, protocol="bop24"), images)
    res = out / bop.results_name(method, dataset, split)
    bop.write_results(res, ests)
    bop.write_uncertainty(bop.uncertainty_path(res), res.name, uncs)
    return res


# --------------------------------------------------------------------------- ground truth
def row_truth(scene: SimScene) -> dict[int, int]:
    """PoseMeasurement row -> index of the true instance it observes."""
    return {d.row: j for f, tr in zip(scene.frames, scene.truth) for d, j in zip(f.measurements, tr)}


def match_landmarks(scene: SimScene, observations: list[list]) -> dict[int, int]:
    """Landmark index -> true instance, by majority over the landmark's observations
    (``SequenceResult.observations``)."""
    truth = row_truth(scene)
    votes: dict[int, list[int]] = {}
    for obs in observations:
        for o in obs:
            votes.setdefault(o.landmark, []).append(truth[o.row])
    return {lm: int(np.bincount(v).argmax()) for lm, v in votes.items()}
