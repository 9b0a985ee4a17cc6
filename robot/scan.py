"""Robot scans: the camera on a Panda's flange moves along a smooth joint-space
trajectory through viewpoints that look at a target (world = robot base, mm, rad).

Viewpoints: camera positions on a shell around the target (distance, elevation, and
azimuth around the direction from the target towards the robot base), each looking at
the target; the flange pose follows from the hand-eye transform, joint angles from
damped-least-squares IK seeded from the previous viewpoint (``robot.kinematics.ik``),
and the frames from a minimum-jerk interpolation in joint space. Used by ``datagen
scan`` (``datagen.scan``) and by the SLAM simulation (``slam.simulate``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from evaluation.geometry.transforms import inv_T, look_at, make_T

from . import kinematics as kin


def hand_eye(t: Sequence[float] = (0.0, 60.0, 50.0),
             rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The hand-eye transform of a camera on the flange.

    Args:
        t: (3,) camera origin in the flange frame, mm.
        rpy: (3,) camera axes in the flange frame, xyz Euler angles in deg (zero: the
            camera axes along the flange axes).

    Returns:
        (4, 4) ``T_flange_cam`` (maps camera to flange coordinates).
    """
    R = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()
    return make_T(R, np.array(t, float))


def plan_scan(rng: np.random.Generator, target: np.ndarray, n_frames: int,
              T_flange_cam: np.ndarray, n_waypoints: int = 4,
              distance: tuple[float, float] = (350.0, 550.0),
              elevation: tuple[float, float] = (40.0, 75.0), azimuth_span: float = 100.0,
              tries: int = 30, ik_restarts: int = 4, max_joint_step: float = 1.2,
              random_direction: bool = False, hint: str = "") -> np.ndarray:
    """Joint trajectory of a Panda scan whose camera sweeps around ``target``.

    ``max(2, min(n_waypoints, n_frames))`` viewpoints sweep ``azimuth_span`` in one
    direction, centred on the direction from the target towards the base. For each, up
    to ``tries`` random viewpoints (distance, elevation, azimuth jitter of 0.05 rad) are
    drawn until IK converges within the joint limits without moving a joint more than
    ``max_joint_step`` from the previous viewpoint, so the arm never flips configuration.
    IK starts from ``kinematics.Q_READY`` with ``ik_restarts`` random restarts for the
    first viewpoint, and from the previous solution without restarts afterwards.

    Args:
        rng: random generator (the draws, in order: the sweep direction when
            ``random_direction``, then per try distance, elevation, azimuth jitter, IK seed).
        target: (3,) point looked at, base frame, mm.
        n_frames: number of frames of the trajectory.
        T_flange_cam: (4, 4) hand-eye transform (``hand_eye``), mm.
        n_waypoints: number of viewpoints (at least 2, at most ``n_frames``).
        distance: camera-to-target distance range, mm.
        elevation: elevation range of the camera above the target, deg.
        azimuth_span: azimuth range swept, deg.
        tries: random viewpoints tried per waypoint.
        ik_restarts: random IK restarts for the first viewpoint.
        max_joint_step: largest joint move between viewpoints, rad.
        random_direction: sweep clockwise or counter-clockwise at random (else always
            with increasing azimuth).
        hint: appended to the error message.

    Returns:
        (n_frames, 7) joint angles, rad.

    Raises:
        RuntimeError: when no viewpoint of a waypoint is reachable in ``tries`` tries.
    """
    T_cf = inv_T(T_flange_cam)
    base_dir = np.arctan2(-target[1], -target[0])  # from the target towards the base
    n_way = max(2, min(n_waypoints, n_frames))
    sweep = np.linspace(-0.5, 0.5, n_way) * np.deg2rad(azimuth_span)
    if random_direction:
        sweep = sweep * rng.choice([-1.0, 1.0])
    q_prev = kin.Q_READY.copy()
    qs: list[np.ndarray] = []
    for k, az0 in enumerate(sweep):
        for _ in range(tries):
            d = rng.uniform(*distance)
            el = np.deg2rad(rng.uniform(*elevation))
            az = base_dir + az0 + rng.normal(0, 0.05)
            eye = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                         np.sin(el)])
            q, ok, _, _ = kin.ik(look_at(eye, target) @ T_cf, q_prev,
                                 n_restarts=ik_restarts if not qs else 0,
                                 restart_seed=int(rng.integers(1 << 30)))
            if ok and (not qs or np.abs(q - q_prev).max() <= max_joint_step):
                qs.append(q)
                q_prev = q
                break
        else:
            raise RuntimeError(f"no reachable viewpoint {k} around {np.round(target)} mm in "
                               f"{tries} tries" + (f": {hint}" if hint else ""))
    return kin.smooth_trajectory(np.array(qs), n_frames)
