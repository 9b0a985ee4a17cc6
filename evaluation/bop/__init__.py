"""BOP dataset format: typed readers and atomic writers (bop_toolkit-compatible).

Every reader raises :class:`FormatError` (a ValueError) with a one-line message that
names the file and the field; every writer writes to a temporary name and renames.
"""

from .atomic import atomic_path, write_json
from .dataset import (
    DatasetNotFoundError,
    bop_root,
    image_size,
    list_images,
    list_scenes,
    list_splits,
    locate_dataset,
    models_dir,
    scene_dir,
    split_dir,
)
from .images import (
    image_path,
    read_depth,
    read_depth_exr,
    read_mask,
    read_primitive,
    read_rgb,
    write_depth,
    write_depth_exr,
    write_mask,
    write_primitive,
    write_rgb,
)
from .models import (
    ContinuousSymmetry,
    ModelInfo,
    compute_model_info,
    load_model,
    model_path,
    read_models_info,
    read_ply_vertices,
    save_model,
    write_models_info,
)
from .results import (
    Estimate,
    Uncertainty,
    parse_results_name,
    read_results,
    read_uncertainty,
    results_name,
    uncertainty_path,
    write_results,
    write_uncertainty,
)
from .scene import (
    CameraInfo,
    DatasetCamera,
    GtInfo,
    GtPose,
    RobotFrame,
    RobotScene,
    read_camera_json,
    read_scene_camera,
    read_scene_gt,
    read_scene_gt_info,
    read_scene_robot,
    write_camera_json,
    write_scene_camera,
    write_scene_gt,
    write_scene_gt_info,
    write_scene_robot,
)
from .targets import (
    ImageTarget,
    Target,
    read_targets,
    read_targets_bop24,
    targets_path,
    write_targets,
    write_targets_bop24,
)
from .validate import ROTATION_TOL, FormatError

__all__ = [name for name in dir() if not name.startswith("_")]
