"""Per-scene annotation files of a BOP scenewise dataset.

``scene_camera.json``: per image ``cam_K`` (row-major 3x3), ``depth_scale``
(depth image value x depth_scale = mm), optional ``cam_R_w2c`` / ``cam_t_w2c`` (mm).
``scene_gt.json``: per image a list of ``{obj_id, cam_R_m2c, cam_t_m2c}`` (mm).
``scene_gt_info.json``: per image a list of ``{bbox_obj, bbox_visib, px_count_all,
px_count_valid, px_count_visib, visib_fract}`` in the order of scene_gt.
``scene_robot.json`` (this project): the robot of a scan sequence, see RobotScene.
Also the dataset-level ``camera.json`` (fx, fy, cx, cy, width, height, depth_scale).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import write_json
from .validate import (
    FormatError,
    as_array,
    as_float,
    as_int,
    as_rotation,
    int_key,
    load_json,
    require,
)


@dataclass(frozen=True)
class CameraInfo:
    """Camera of one image.

    Attributes:
        K: (3, 3) intrinsic matrix, px.
        depth_scale: mm per depth-image unit, None when not given.
        R_w2c: (3, 3) world-to-camera rotation, or None.
        t_w2c: (3,) world-to-camera translation, mm, or None.
    """

    K: np.ndarray
    depth_scale: float | None = None
    R_w2c: np.ndarray | None = None
    t_w2c: np.ndarray | None = None


@dataclass(frozen=True)
class GtPose:
    """One GT instance.

    Attributes:
        obj_id: object id.
        R: (3, 3) model-to-camera rotation.
        t: (3,) model-to-camera translation, mm.
    """

    obj_id: int
    R: np.ndarray
    t: np.ndarray


@dataclass(frozen=True)
class GtInfo:
    """Visibility statistics of one GT instance (bbox as x, y, w, h in px)."""

    bbox_obj: tuple[int, int, int, int]
    bbox_visib: tuple[int, int, int, int]
    px_count_all: int
    px_count_valid: int
    px_count_visib: int
    visib_fract: float


@dataclass(frozen=True)
class DatasetCamera:
    """``camera.json`` of a dataset: image size (px), K (3, 3), depth_scale."""

    width: int
    height: int
    K: np.ndarray
    depth_scale: float = 1.0


@dataclass(frozen=True)
class RobotFrame:
    """Robot state at one image.

    Attributes:
        joints: (J,) joint angles, rad.
        R_f2b: (3, 3) flange-to-base rotation.
        t_f2b: (3,) flange-to-base translation, mm.
    """

    joints: np.ndarray
    R_f2b: np.ndarray
    t_f2b: np.ndarray


@dataclass(frozen=True)
class RobotScene:
    """``scene_robot.json``. The world frame of the scene is the robot base.

    Attributes:
        robot: robot name.
        R_c2f: (3, 3) hand-eye rotation, camera to flange.
        t_c2f: (3,) hand-eye translation, camera to flange, mm.
        frames: a RobotFrame per image id.
    """

    robot: str
    R_c2f: np.ndarray
    t_c2f: np.ndarray
    frames: dict[int, RobotFrame] = field(default_factory=dict)

    def world_to_camera(self, im_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The world-to-camera pose of image ``im_id``, as in scene_camera.json.

        Returns:
            R_w2c (3, 3) and t_w2c (3,) mm.
        """
        fr = self.frames[im_id]
        R_c2b = fr.R_f2b @ self.R_c2f
        t_c2b = fr.R_f2b @ self.t_c2f + fr.t_f2b
        return R_c2b.T, -R_c2b.T @ t_c2b


def _per_image(path: Path) -> dict[int, object]:
    data = load_json(path)
    if not isinstance(data, dict):
        raise FormatError(path, None, "expected a JSON object keyed by image id")
    return {int_key(k, path): v for k, v in data.items()}


def read_scene_camera(path: str | Path) -> dict[int, CameraInfo]:
    """Read ``scene_camera.json`` into ``{im_id: CameraInfo}``."""
    path = Path(path)
    out = {}
    for im_id, e in _per_image(path).items():
        f = str(im_id)
        K = as_array(require(e, "cam_K", path, f), (3, 3), path, f"{f}.cam_K")
        ds = e.get("depth_scale")  # type: ignore[union-attr]
        ds = None if ds is None else as_float(ds, path, f"{f}.depth_scale", positive=True)
        R = t = None
        if "cam_R_w2c" in e or "cam_t_w2c" in e:  # type: ignore[operator]
            R = as_rotation(require(e, "cam_R_w2c", path, f), path, f"{f}.cam_R_w2c")
            t = as_array(require(e, "cam_t_w2c", path, f), (3,), path, f"{f}.cam_t_w2c")
        out[im_id] = CameraInfo(K=K, depth_scale=ds, R_w2c=R, t_w2c=t)
    return out


def write_scene_camera(path: str | Path, cameras: dict[int, CameraInfo]) -> None:
    """Write ``{im_id: CameraInfo}`` as ``scene_camera.json`` (atomically)."""
    out = {}
    for im_id, c in cameras.items():
        e: dict = {"cam_K": np.asarray(c.K, float).reshape(9).tolist()}
        if c.depth_scale is not None:
            e["depth_scale"] = float(c.depth_scale)
        if c.R_w2c is not None:
            e["cam_R_w2c"] = np.asarray(c.R_w2c, float).reshape(9).tolist()
            e["cam_t_w2c"] = np.asarray(c.t_w2c, float).reshape(3).tolist()
        out[int(im_id)] = e
    write_json(path, out)


def read_scene_gt(path: str | Path) -> dict[int, list[GtPose]]:
    """Read ``scene_gt.json`` into ``{im_id: [GtPose, ...]}`` (GT ids = list order)."""
    path = Path(path)
    out = {}
    for im_id, lst in _per_image(path).items():
        if not isinstance(lst, list):
            raise FormatError(path, str(im_id), "expected a list of GT instances")
        poses = []
        for gt_id, e in enumerate(lst):
            f = f"{im_id}[{gt_id}]"
            poses.append(GtPose(
                obj_id=as_int(require(e, "obj_id", path, f), path, f"{f}.obj_id", minimum=1),
                R=as_rotation(require(e, "cam_R_m2c", path, f), path, f"{f}.cam_R_m2c"),
                t=as_array(require(e, "cam_t_m2c", path, f), (3,), path, f"{f}.cam_t_m2c"),
            ))
        out[im_id] = poses
    return out


def write_scene_gt(path: str | Path, scene_gt: dict[int, list[GtPose]]) -> None:
    """Write ``{im_id: [GtPose, ...]}`` as ``scene_gt.json`` (atomically)."""
    write_json(path, {
        int(im_id): [
            {"obj_id": int(g.obj_id), "cam_R_m2c": np.asarray(g.R, float).reshape(9).tolist(),
             "cam_t_m2c": np.asarray(g.t, float).reshape(3).tolist()}
            for g in poses
        ]
        for im_id, poses in scene_gt.items()
    })


def _bbox(value: object, path: Path, field: str) -> tuple[int, int, int, int]:
    arr = as_array(value, (4,), path, field)
    if np.any(arr != np.round(arr)):
        raise FormatError(path, field, "bbox entries must be integers (x, y, w, h)")
    return tuple(int(v) for v in arr)  # type: ignore[return-value]


def read_scene_gt_info(path: str | Path) -> dict[int, list[GtInfo]]:
    """Read ``scene_gt_info.json`` into ``{im_id: [GtInfo, ...]}``."""
    path = Path(path)
    out = {}
    for im_id, lst in _per_image(path).items():
        if not isinstance(lst, list):
            raise FormatError(path, str(im_id), "expected a list of GT info entries")
        infos = []
        for gt_id, e in enumerate(lst):
            f = f"{im_id}[{gt_id}]"
            vf = as_float(require(e, "visib_fract", path, f), path, f"{f}.visib_fract")
            if not 0.0 <= vf <= 1.0:
                raise FormatError(path, f"{f}.visib_fract", f"must be in [0, 1], got {vf}")
            infos.append(GtInfo(
                bbox_obj=_bbox(require(e, "bbox_obj", path, f), path, f"{f}.bbox_obj"),
                bbox_visib=_bbox(require(e, "bbox_visib", path, f), path, f"{f}.bbox_visib"),
                px_count_all=as_int(require(e, "px_count_all", path, f), path, f"{f}.px_count_all", 0),
                px_count_valid=as_int(require(e, "px_count_valid", path, f), path, f"{f}.px_count_valid", 0),
                px_count_visib=as_int(require(e, "px_count_visib", path, f), path, f"{f}.px_count_visib", 0),
                visib_fract=vf,
            ))
        out[im_id] = infos
    return out


def write_scene_gt_info(path: str | Path, gt_info: dict[int, list[GtInfo]]) -> None:
    """Write ``{im_id: [GtInfo, ...]}`` as ``scene_gt_info.json`` (atomically)."""
    write_json(path, {
        int(im_id): [
            {"bbox_obj": [int(v) for v in g.bbox_obj], "bbox_visib": [int(v) for v in g.bbox_visib],
             "px_count_all": int(g.px_count_all), "px_count_valid": int(g.px_count_valid),
             "px_count_visib": int(g.px_count_visib), "visib_fract": float(g.visib_fract)}
            for g in infos
        ]
        for im_id, infos in gt_info.items()
    })


def read_camera_json(path: str | Path) -> DatasetCamera:
    """Read a dataset's ``camera.json`` (fx, fy, cx, cy, width, height, depth_scale)."""
    path = Path(path)
    c = load_json(path)
    g = {k: as_float(require(c, k, path, ""), path, k) for k in ("fx", "fy", "cx", "cy")}
    w = as_int(require(c, "width", path, ""), path, "width", minimum=1)
    h = as_int(require(c, "height", path, ""), path, "height", minimum=1)
    ds = as_float(c.get("depth_scale", 1.0), path, "depth_scale", positive=True)
    K = np.array([[g["fx"], 0.0, g["cx"]], [0.0, g["fy"], g["cy"]], [0.0, 0.0, 1.0]])
    return DatasetCamera(width=w, height=h, K=K, depth_scale=ds)


def write_camera_json(path: str | Path, cam: DatasetCamera) -> None:
    """Write a dataset's ``camera.json`` (atomically)."""
    K = np.asarray(cam.K, float)
    write_json(path, {"cx": float(K[0, 2]), "cy": float(K[1, 2]), "depth_scale": float(cam.depth_scale),
                      "fx": float(K[0, 0]), "fy": float(K[1, 1]), "height": int(cam.height),
                      "width": int(cam.width)})


def read_scene_robot(path: str | Path) -> RobotScene:
    """Read ``scene_robot.json``::

        {"robot": NAME, "R_c2f": [9], "t_c2f": [3],
         "images": {"IMID": {"joints": [rad, ...], "R_f2b": [9], "t_f2b": [3]}}}
    """
    path = Path(path)
    d = load_json(path)
    robot = require(d, "robot", path, "")
    if not isinstance(robot, str) or not robot:
        raise FormatError(path, "robot", "expected a non-empty robot name")
    R_c2f = as_rotation(require(d, "R_c2f", path, ""), path, "R_c2f")
    t_c2f = as_array(require(d, "t_c2f", path, ""), (3,), path, "t_c2f")
    images = require(d, "images", path, "")
    if not isinstance(images, dict):
        raise FormatError(path, "images", "expected a JSON object keyed by image id")
    frames = {}
    n_joints = None
    for key, e in images.items():
        im_id = int_key(key, path, "images")
        f = f"images.{key}"
        joints = require(e, "joints", path, f)
        if not isinstance(joints, list) or not joints:
            raise FormatError(path, f"{f}.joints", "expected a non-empty list of joint angles (rad)")
        j = as_array(joints, (len(joints),), path, f"{f}.joints")
        if n_joints is not None and len(j) != n_joints:
            raise FormatError(path, f"{f}.joints", f"expected {n_joints} joints like the other images, got {len(j)}")
        n_joints = len(j)
        frames[im_id] = RobotFrame(
            joints=j,
            R_f2b=as_rotation(require(e, "R_f2b", path, f), path, f"{f}.R_f2b"),
            t_f2b=as_array(require(e, "t_f2b", path, f), (3,), path, f"{f}.t_f2b"),
        )
    return RobotScene(robot=robot, R_c2f=R_c2f, t_c2f=t_c2f, frames=frames)


def write_scene_robot(path: str | Path, scene: RobotScene) -> None:
    """Write a RobotScene as ``scene_robot.json`` (atomically)."""
    write_json(path, {
        "robot": scene.robot,
        "R_c2f": np.asarray(scene.R_c2f, float).reshape(9).tolist(),
        "t_c2f": np.asarray(scene.t_c2f, float).reshape(3).tolist(),
        "images": {
            str(k): {"joints": np.asarray(fr.joints, float).tolist(),
                     "R_f2b": np.asarray(fr.R_f2b, float).reshape(9).tolist(),
                     "t_f2b": np.asarray(fr.t_f2b, float).reshape(3).tolist()}
            for k, fr in sorted(scene.frames.items())
        },
    })
