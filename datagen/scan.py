"""Robot scan sequences: the camera on a Franka Panda's flange moves along a smooth
joint-space trajectory through viewpoints that look at the objects on the table.

Viewpoints: camera positions on a shell around the objects' centroid (config
distance, elevation, azimuth around the direction towards the robot base), each
looking at the centroid; the flange pose follows from the hand-eye transform, joint
angles from damped-least-squares IK (seeded from the previous viewpoint), and the
frames from a minimum-jerk interpolation in joint space (``robot.scan.plan_scan``
with the ``scan`` section of the config). World = robot base.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evaluation import bop
from robot import kinematics as kin
from robot.scan import hand_eye
from robot.scan import plan_scan as plan_joints

from .config import ScanConfig


@dataclass(frozen=True)
class Scan:
    """A robot scan.

    Attributes:
        joints: (F, 7) joint angles per frame, rad.
        T_base_flange: (F, 4, 4) flange poses in the base frame, mm.
        cameras: (R_w2c (3, 3), t_w2c (3,) mm) per frame.
        T_flange_cam: (4, 4) hand-eye transform, mm.
    """

    joints: np.ndarray
    T_base_flange: np.ndarray
    cameras: list[tuple[np.ndarray, np.ndarray]]
    T_flange_cam: np.ndarray


def scan_from_config(rng: np.random.Generator, cfg: ScanConfig, target: np.ndarray, n_frames: int,
                     tries: int = 40, max_joint_step: float = 1.2) -> Scan:
    """The scan of ``cfg`` looking at ``target``: ``robot.scan.plan_scan`` with the
    config's hand-eye, viewpoint ranges and IK restarts (sweep direction at random).

    Args:
        rng: random generator.
        cfg: the ``scan`` section of the datagen config.
        target: (3,) point looked at, base (world) frame, mm.
        n_frames: number of frames.
        tries: random viewpoints tried per waypoint.
        max_joint_step: largest joint move between viewpoints, rad (no configuration flips).

    Returns:
        The joints, the flange poses by forward kinematics and the cameras of the frames.
    """
    T_fc = hand_eye(cfg.hand_eye_t, cfg.hand_eye_rpy)
    joints = plan_joints(rng, target, n_frames, T_fc, n_waypoints=cfg.waypoints,
                         distance=cfg.distance, elevation=cfg.elevation,
                         azimuth_span=cfg.azimuth_span, tries=tries, ik_restarts=cfg.ik_restarts,
                         max_joint_step=max_joint_step, random_direction=True,
                         hint="move scan.table_centre closer to the robot or shrink scan.distance")
    T_bf = kin.fk(joints)
    cams = []
    for T in T_bf:
        T_bc = T @ T_fc
        R_w2c = T_bc[:3, :3].T
        cams.append((R_w2c, -R_w2c @ T_bc[:3, 3]))
    return Scan(joints=joints, T_base_flange=T_bf, cameras=cams, T_flange_cam=T_fc)


def robot_scene(scan: Scan) -> bop.RobotScene:
    """The ``scene_robot.json`` content of a scan (camera-to-flange hand-eye, flange-to-base poses)."""
    frames = {i: bop.RobotFrame(joints=q, R_f2b=T[:3, :3], t_f2b=T[:3, 3])
              for i, (q, T) in enumerate(zip(scan.joints, scan.T_base_flange))}
    return bop.RobotScene(robot=kin.ROBOT_NAME, R_c2f=scan.T_flange_cam[:3, :3], t_c2f=scan.T_flange_cam[:3, 3],
                          frames=frames)
