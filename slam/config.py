"""Validated slam configuration (pydantic), read from ``configs/slam/*.yaml``.

Lengths in mm, angles in degrees (user-facing; converted to rad where used). An
invalid file or override fails with one line naming the file and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from prima6d_common.config import ConfigError, StrictConfig, load_yaml  # noqa: F401  (ConfigError re-exported)


class Isam2Config(StrictConfig):
    """iSAM2 (one update per frame). A variable is relinearized when its update exceeds
    these thresholds (per tangent component)."""

    relinearize_rot_deg: float = Field(0.5, gt=0)
    relinearize_trans_mm: float = Field(2.0, gt=0)
    relinearize_skip: int = Field(10, ge=1)  # check for relinearization every N updates
    final_updates: int = Field(5, ge=0)  # updates after the last frame (0: none), see graph.Isam2
    final_scale: float = Field(0.001, gt=0, le=1)  # thresholds of the final updates, relative


class BatchConfig(StrictConfig):
    """Levenberg-Marquardt over the whole sequence."""

    max_iterations: int = Field(100, ge=1)
    relative_error_tol: float = Field(1e-10, ge=0)
    absolute_error_tol: float = Field(1e-10, ge=0)


class SolverConfig(StrictConfig):
    """``chain_sigma``: sigma (rad and mm) of the structural factor between consecutive
    cameras that keeps iSAM2 updates short (see slam.graph); 0 = no such factor."""

    mode: Literal["isam2", "batch"] = "isam2"
    chain_sigma: float = Field(1e4, ge=0)
    isam2: Isam2Config = Isam2Config()
    batch: BatchConfig = BatchConfig()


class RobustConfig(StrictConfig):
    """M-estimator on every object factor; ``k`` is the threshold on the norm of the
    whitened residual (in sigmas)."""

    kernel: Literal["none", "huber", "cauchy"] = "cauchy"
    k: float = Field(3.0, gt=0)


class CameraConfig(StrictConfig):
    """Camera pose factor B -> C_t. ``fk``: covariance J diag(joint_sigma^2) J^T from the
    FK Jacobian plus a floor diag(floor^2); ``fixed``: diag(rot_sigma^2, trans_sigma^2).
    Frames without joint angles (scene_camera.json poses) always use ``fixed``."""

    noise: Literal["fk", "fixed"] = "fk"
    joint_sigma_deg: float = Field(0.02, ge=0)
    floor_rot_deg: float = Field(0.01, gt=0)
    floor_trans_mm: float = Field(0.1, gt=0)
    rot_sigma_deg: float = Field(0.1, gt=0)
    trans_sigma_mm: float = Field(1.0, gt=0)


class BasePriorConfig(StrictConfig):
    """Prior on the robot base B at the identity (the world frame is the base)."""

    rot_sigma_deg: float = Field(1e-4, gt=0)
    trans_sigma_mm: float = Field(1e-3, gt=0)


class ObjectsConfig(StrictConfig):
    """Object pose factor C_t -> O_k. Covariance ``weight * s * diag(rot_sigma^2 (x3),
    trans_sigma^2 (x3))`` with s = ||sigma_valid|| of the estimate (``default_sigma_norm``
    without a sidecar): the paper's diag(||sigma_valid||) with units attached.

    ``range_ratio``: the translation sigma along the camera's line of sight to the object
    is ``range_ratio`` times the sigma across it (1 = isotropic, the paper's). A pose from
    2D keypoints (PnP) knows the object's depth far worse than its image position: the
    line of sight of each view constrains the position, and views from other directions
    fix the depth. The association gate measures distances along the line of sight in
    the same units (divided by ``range_ratio``)."""

    rot_sigma_deg: float = Field(3.0, gt=0)
    trans_sigma_mm: float = Field(6.0, gt=0)
    range_ratio: float = Field(30.0, ge=1)
    weight: float = Field(1.0, gt=0)
    default_sigma_norm: float = Field(1.0, gt=0)
    drop_no_valid_axis: bool = True  # skip estimates whose sidecar has no valid axis (s = inf)
    min_score: float = 0.0  # skip estimates below this score


class SymmetryConfig(StrictConfig):
    """Which factor form an object gets (see docs/slam.md)."""

    discrete: Literal["axis", "snap"] = "axis"  # cyclic discrete symmetries: two-point form or snapped pose
    axis_point: float = Field(0.5, gt=0)  # O_ka lies axis_point * diameter from O_kc (mm)
    from_uncertainty: bool = False  # objects whose estimates mostly have one valid axis get the axis form
    uncertainty_fraction: float = Field(0.5, gt=0, le=1)


class AssociationConfig(StrictConfig):
    """Instances of one object id: a detection joins the nearest landmark whose centre
    (world frame) is within ``gate * diameter``, else starts a new landmark."""

    gate: float = Field(0.5, gt=0)


class OutputConfig(StrictConfig):
    min_observations: int = Field(1, ge=1)  # landmarks seen in fewer frames are not written
    per_frame: Literal["all", "observed"] = "all"  # rows per frame: every landmark, or those seen there


class SlamConfig(StrictConfig):
    """The whole slam configuration."""

    solver: SolverConfig = SolverConfig()
    robust: RobustConfig = RobustConfig()
    camera: CameraConfig = CameraConfig()
    base_prior: BasePriorConfig = BasePriorConfig()
    objects: ObjectsConfig = ObjectsConfig()
    symmetry: SymmetryConfig = SymmetryConfig()
    association: AssociationConfig = AssociationConfig()
    output: OutputConfig = OutputConfig()


def load_config(path: str | Path | None, **overrides: object) -> SlamConfig:
    """Read and validate a YAML config, then apply dotted overrides.

    Args:
        path: the YAML file; None for the defaults.
        **overrides: dotted keys such as ``{"solver.mode": "batch"}`` (None values are
            skipped).

    Returns:
        The validated configuration.

    Raises:
        ConfigError: naming the file and the field.
    """
    return load_yaml(SlamConfig, path, **overrides)
