"""``slam refine`` I/O: read a dataset and single-view results, refine every scene,
write the refined results (BOP CSV), the world-frame poses and the jitter report.

Camera poses per image: forward kinematics of the joints in ``scene_robot.json``
composed with its hand-eye transform (a Panda; another robot's recorded flange poses
are used as they are), else ``cam_R_w2c`` / ``cam_t_w2c`` of ``scene_camera.json``.

Outputs for ``--out X.csv`` (a ``METHOD_DATASET-SPLIT.csv`` name):

- ``X.csv``: per image of every refined scene, each landmark mapped into that image's
  refined camera (score: the landmark's score; time: the image's single-view time plus
  the refinement time of the frame).
- ``X.world.json``: per scene the refined world-frame (robot base) object poses and
  camera poses.
- ``X.jitter.json``: per landmark the spread of its world pose over the frames where
  it was seen: ``before`` (single-view estimates through the measured cameras),
  ``after`` (the refined per-frame output through the same measured cameras) and,
  for iSAM2, ``online`` (the estimate right after each frame's update).

Every file is written to a temporary name and renamed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from evaluation import bop
from evaluation.geometry.transforms import inv_T, make_T
from prima6d_common.tmpfiles import clean_stale
from robot import kinematics as kin

from .association import world_pose
from .config import SlamConfig
from .graph import camera_covariance
from .metrics import spread
from .solve import (
    SequenceResult,
    camera_frame_pose,
    observations_by_landmark,
    refine_sequence,
    resolve_forms,
)
from .types import Frame, PoseMeasurement, orthonormalize


@dataclass
class RefineReport:
    """What ``refine_dataset`` did: output paths, per-scene results and jitter rows."""

    out: Path
    world: Path
    jitter: Path
    uncertainty: Path | None
    scenes: dict[int, SequenceResult] = field(default_factory=dict)
    jitter_rows: list[dict] = field(default_factory=list)
    n_estimates: int = 0
    camera_source: dict[int, str] = field(default_factory=dict)


def sidecar_paths(out: str | Path) -> tuple[Path, Path]:
    """(world-frame JSON, jitter JSON) beside a refined results file ``X.csv``."""
    p = Path(out)
    return p.with_name(p.stem + ".world.json"), p.with_name(p.stem + ".jitter.json")


def _row_field(path: Path, i: int, name: str) -> str:
    return f"row {i + 1}.{name}" if path.suffix != ".json" else f"[{i}].{name}"


def scene_cameras(sdir: Path, cfg: SlamConfig) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], str]:
    """Measured camera poses of a scene.

    Args:
        sdir: the scene folder (scene_robot.json or scene_camera.json).
        cfg: the configuration (camera noise).

    Returns:
        ``{im_id: (T_wc (4, 4) mm, covariance (6, 6) [rot rad; trans mm])}`` and their
        source (``fk``, ``flange`` or ``scene_camera``).
    """
    robot_path = sdir / "scene_robot.json"
    cov_fixed = camera_covariance(cfg, mode="fixed")
    if robot_path.is_file():
        robot = bop.read_scene_robot(robot_path)
        T_fc = make_T(orthonormalize(robot.R_c2f), robot.t_c2f)
        out = {}
        use_fk = robot.robot == kin.ROBOT_NAME
        for im, fr in robot.frames.items():
            if use_fk and len(fr.joints) != kin.N_JOINTS:
                raise bop.FormatError(robot_path, f"images.{im}.joints",
                                      f"a {kin.ROBOT_NAME} has {kin.N_JOINTS} joints, got {len(fr.joints)}")
            if use_fk:
                out[im] = (kin.camera_pose(fr.joints, T_fc), camera_covariance(cfg, fr.joints, T_fc))
            else:
                out[im] = (make_T(orthonormalize(fr.R_f2b), fr.t_f2b) @ T_fc, cov_fixed)
        return out, "fk" if use_fk else "flange"
    cam_path = sdir / "scene_camera.json"
    if not cam_path.is_file():
        raise bop.FormatError(sdir, None, "scene has neither scene_robot.json nor scene_camera.json")
    cams = bop.read_scene_camera(cam_path)
    return {im: (inv_T(make_T(orthonormalize(c.R_w2c), c.t_w2c)), cov_fixed) for im, c in cams.items()
            if c.R_w2c is not None}, "scene_camera"


def load_frames(data: Path, split: str, results: Path, ests: list[bop.Estimate],
                uncs: list[bop.Uncertainty] | None, cfg: SlamConfig
                ) -> tuple[dict[int, list[Frame]], dict[int, str]]:
    """Frames per scene (every image with a camera pose, in id order) carrying the
    estimates of ``results``.

    Args:
        data: dataset folder.
        split: the split.
        results: the results file (named in errors).
        ests: its estimates.
        uncs: their uncertainty sidecar records, or None.
        cfg: the configuration.

    Returns:
        ``{scene_id: [Frame]}`` and the camera source per scene.

    Raises:
        FormatError: rows without a scene or camera.
    """
    by_scene: dict[int, list[Frame]] = {}
    sources: dict[int, str] = {}
    rows: dict[int, dict[int, list[int]]] = {}  # scene -> image -> rows, in file order
    for i, e in enumerate(ests):
        rows.setdefault(e.scene_id, {}).setdefault(e.im_id, []).append(i)
    for s in sorted(rows):
        sdir = bop.scene_dir(data, split, s)
        if not sdir.is_dir():
            first_row = next(iter(rows[s].values()))[0]
            raise bop.FormatError(results, _row_field(results, first_row, "scene_id"),
                                  f"scene {s} not found ({sdir})")
        cams, sources[s] = scene_cameras(sdir, cfg)
        frames = []
        for im, idx in sorted(rows[s].items()):
            if im not in cams:
                where = "scene_robot.json" if sources[s] != "scene_camera" else "cam_R_w2c in scene_camera.json"
                raise bop.FormatError(results, _row_field(results, idx[0], "im_id"),
                                      f"scene {s} image {im} has no camera pose ({where} of {sdir})")
        for im in sorted(cams):
            T_wc, cov = cams[im]
            dets = []
            t_img = -1.0
            for i in rows[s].get(im, []):
                e = ests[i]
                u = uncs[i] if uncs is not None else None
                dets.append(PoseMeasurement(obj_id=e.obj_id, R=orthonormalize(e.R), t=e.t, score=e.score,
                                      sigma_norm=u.sigma_valid_norm if u else cfg.objects.default_sigma_norm,
                                      valid_axes=u.valid_axes if u else None, row=i,
                                      depth_refined=bool(u and u.depth_refined)))
                t_img = e.time
            frames.append(Frame(im_id=im, T_wc=T_wc, cov=cov, measurements=tuple(dets), time=t_img))
        by_scene[s] = frames
    return by_scene, sources


def jitter_rows(scene_id: int, frames: list[Frame], res: SequenceResult) -> list[dict]:
    """Per landmark: spread of its world pose over the frames where it was seen (see the
    module docstring): {scene_id, landmark, obj_id, form, n_obs, before, after, online},
    each spread a dict {trans_mm, rot_deg} (rot_deg None for the point form)."""
    obs_by_lm = observations_by_landmark(res.observations)
    out = []
    for lm in res.landmarks:
        obs = obs_by_lm.get(lm.index, [])
        before_R, before_t, after_R, after_t = [], [], [], []
        for o in obs:
            T_wc = frames[o.frame].T_wc
            R, t = world_pose(T_wc, o.R, o.t)
            before_R.append(R)
            before_t.append(t)
            R, t = world_pose(T_wc, *camera_frame_pose(res, lm, o.frame))
            after_R.append(R)
            after_t.append(t)
        row = {"scene_id": scene_id, "landmark": lm.index, "obj_id": lm.obj_id, "form": lm.form.kind,
               "n_obs": lm.n_obs}
        for name, Rs, ts in (("before", before_R, before_t), ("after", after_R, after_t)):
            row[name] = _spread_dict(lm.form, Rs, ts)
        if lm.index in res.online:
            on = res.online[lm.index]
            row["online"] = _spread_dict(lm.form, [r for _, r, _ in on], [t for _, _, t in on])
        out.append(row)
    return out


def _spread_dict(form, Rs: list[np.ndarray], ts: list[np.ndarray]) -> dict:
    dt, dr = spread(form, np.array(Rs), np.array(ts))
    return {"trans_mm": round(dt, 6), "rot_deg": None if dr is None else round(dr, 6)}


def _pose_json(R: np.ndarray, t: np.ndarray) -> dict:
    return {"R": np.asarray(R, float).reshape(9).tolist(), "t": np.asarray(t, float).reshape(3).tolist()}


def refine_dataset(data: str | Path, split: str, results: str | Path, out: str | Path, cfg: SlamConfig,
                   uncertainty: str | Path | None = None,
                   progress: Callable[[int, int], None] | None = None) -> RefineReport:
    """Refine every scene of ``results`` (see the module docstring).

    Args:
        data: BOP dataset folder. split: split folder name.
        results: single-view results (BOP CSV or JSON).
        out: refined results file, ``METHOD_DATASET-SPLIT.csv``.
        cfg: slam configuration.
        uncertainty: the sidecar; None = ``uncertainty_path(results)`` when it exists,
            else ``objects.default_sigma_norm`` for every estimate.
        progress: called with (frames done, frames in total).
    """
    data, results, out = Path(data), Path(results), Path(out)
    clean_stale(out.parent)  # temporaries of a killed earlier run
    bop.parse_results_name(out)
    if out.resolve() == results.resolve():
        raise bop.FormatError(out, "file name", "the refined results would overwrite the input results")
    world_path, jitter_path = sidecar_paths(out)
    bop.split_dir(data, split)
    infos = bop.read_models_info(bop.models_dir(data) / "models_info.json")
    ests = bop.read_results(results)  # may be empty (e.g. no axis valid): empty outputs, not an error
    for i, e in enumerate(ests):
        if e.obj_id not in infos:
            raise bop.FormatError(results, _row_field(results, i, "obj_id"),
                                  f"object {e.obj_id} not in models_info.json (ids: {sorted(infos)})")
    unc_path = Path(uncertainty) if uncertainty is not None else bop.uncertainty_path(results)
    if uncertainty is None and not unc_path.is_file():
        unc_path = None
    uncs = bop.read_uncertainty(unc_path, ests) if unc_path is not None else None
    by_scene, sources = load_frames(data, split, results, ests, uncs, cfg)
    all_frames = [f for fr in by_scene.values() for f in fr]
    forms = resolve_forms(infos, all_frames, cfg)
    total = len(all_frames)
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    report = RefineReport(out=out, world=world_path, jitter=jitter_path, uncertainty=unc_path, camera_source=sources)
    refined: list[bop.Estimate] = []
    world: dict = {"results": out.name, "input": results.name, "mode": cfg.solver.mode,
                   "robust": cfg.robust.kernel, "scenes": {}}
    min_obs = cfg.output.min_observations
    for s, frames in by_scene.items():
        res = refine_sequence(frames, forms, cfg, progress=tick)
        report.scenes[s] = res
        keep = [lm for lm in res.landmarks if lm.n_obs >= min_obs]
        for i, fr in enumerate(frames):
            t_img = (fr.time if fr.time >= 0 else 0.0) + float(res.frame_times[i])
            for lm in keep:
                if cfg.output.per_frame == "observed" and i not in lm.frames:
                    continue
                R, t = camera_frame_pose(res, lm, i)
                refined.append(bop.Estimate(s, fr.im_id, lm.obj_id, lm.score, R, t, t_img))
        world["scenes"][str(s)] = {
            "camera_source": sources[s],
            "objects": [{"landmark": lm.index, "obj_id": lm.obj_id, "form": lm.form.kind,
                         "form_source": lm.form.source, **_pose_json(lm.R, lm.t),
                         **({"axis": np.asarray(lm.axis, float).tolist()} if lm.form.kind in ("axis", "point")
                            else {}), "n_obs": lm.n_obs,
                         "score": lm.score, "im_ids": [frames[f].im_id for f in lm.frames]} for lm in keep],
            "cameras": {str(fr.im_id): _pose_json(*_w2c(res.cameras[i])) for i, fr in enumerate(frames)},
            "skipped_estimates": res.skipped, "duplicate_estimates": res.dropped,
        }
        report.jitter_rows += [r for r in jitter_rows(s, frames, res) if r["n_obs"] >= min_obs]
    refined.sort(key=lambda e: (e.scene_id, e.im_id, e.obj_id, -e.score))
    bop.write_results(out, refined)
    bop.write_json(world_path, world)
    bop.write_json(jitter_path, {"results": out.name, "landmarks": report.jitter_rows,
                                 "summary": jitter_summary(report.jitter_rows)})
    report.n_estimates = len(refined)
    return report


def _w2c(T_wc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = inv_T(T_wc)
    return T[:3, :3], T[:3, 3]


def jitter_summary(rows: list[dict]) -> dict:
    """Median over the landmarks seen in at least two frames (a single view has no spread)
    of each spread: {before|after|online: {trans_mm, rot_deg}, landmarks: n}; {} if none."""
    out: dict = {}
    rows = [r for r in rows if r["n_obs"] >= 2]
    if rows:
        out["landmarks"] = len(rows)
    for key in ("before", "after", "online"):
        vals = [r[key] for r in rows if key in r]
        if not vals:
            continue
        rot = [v["rot_deg"] for v in vals if v["rot_deg"] is not None]
        out[key] = {"trans_mm": float(np.median([v["trans_mm"] for v in vals])),
                    "rot_deg": float(np.median(rot)) if rot else None}
    return out


def format_spread(d: dict | None) -> tuple[str, str]:
    """('t mm', 'r deg') strings of a spread dict for tables."""
    if d is None:
        return "-", "-"
    r = d["rot_deg"]
    return f"{d['trans_mm']:.2f}", "-" if r is None or not math.isfinite(r) else f"{r:.2f}"
