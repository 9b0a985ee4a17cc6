"""Validated model configuration (pydantic), read from ``configs/model/*.yaml``.

Sections: ``data`` (crops, jitter, augmentation), ``net`` (widths), ``train`` (the pose
network, one per object), ``seg`` (the segmentation network, one per dataset).
An invalid file fails with one line naming the file and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from datagen.config import MaterialConfig, Range
from prima6d_common.config import ConfigError, StrictConfig, load_yaml

#: Default source of the 2D detections of ``model predict`` (library and CLI alike): the run's
#: segmentation network, since test images have no ground truth.
DETECTIONS = "segnet"
#: Default pose fit of ``model predict``: ``box`` (PnP, then the pose that fits the keypoints
#: and fills the detection's box: model/boxfit.py) or ``pnp`` (PnP alone, as the paper).
POSE_FIT = "box"
POSE_FITS = ("box", "pnp")
#: Where sigma_o is calibrated (model/calibrate.py): online renders or a dataset split's GT instances.
CALIBRATION_SOURCES = ("online", "dataset")

__all__ = ["ConfigError", "DataConfig", "ModelConfig", "NetConfig", "OnlineConfig", "SegConfig", "SigmaFitConfig",
           "TrainConfig", "load_config"]


class OnlineConfig(StrictConfig):
    """Crops rendered on the fly (``data.source: online | mix``, :mod:`model.online`).

    Each render is one image of the camera below holding a grid of instances of the object,
    each at its own random rotation and distance; every instance is then cropped as a
    dataset instance is. Set the camera and distances to those of the images the network
    will see (the defaults: ``configs/datagen/demo-train.yaml`` and ``datagen scan``).
    """

    width: int = Field(320, ge=32)  # px of the rendered image
    height: int = Field(240, ge=32)
    fx: float = Field(286.2, gt=0)  # px; fy = fx, principal point at the image centre
    distance: Range = (350.0, 700.0)  # mm, depth (camera z) of the model origin
    rotation: Literal["uniform", "stable"] = "uniform"  # uniform on SO(3), or stable poses seen from above
    elevation: Range = (20.0, 85.0)  # deg, camera elevation over the resting object (rotation: stable)
    # Antialiasing: the sheet is drawn at this factor of width and height (one sample per
    # pixel) and box-filtered down; 1 = none. (Four samples per pixel at 2, as 4x MSAA.)
    supersample: int = Field(2, ge=1, le=4)
    # Sheets drawn in one pyrender call, side by side in its framebuffer (each the image of
    # the camera above, placed by the vertex shader): they share lights and 3 materials,
    # and pyrender's fixed cost per call (model.online, benchmarks/online_source.py)
    sheets_per_render: int = Field(4, ge=1, le=16)
    # Crops held back and handed out in random order, so that a batch mixes the crops of
    # many render calls (each call's crops share its lights and materials); 0 = in order
    shuffle: int = Field(256, ge=0)
    # Neighbours: the probability per instance of another object of the dataset (uniform
    # rotation) placed by its crop but never over the instance (model.online.distractor_poses)
    distractors: float = Field(0.0, ge=0, le=1)
    lights: tuple[int, int] = (1, 3)  # directional lights per render
    intensity: Range = (1.0, 5.0)  # W/m^2 per light (pyrender)
    ambient: Range = (0.05, 0.4)  # ambient light, linear RGB
    materials: MaterialConfig = MaterialConfig(metallic=(0.0, 0.4))
    # Backgrounds, one picked per crop: "textures" (datagen's procedural room textures),
    # "dataset" (random patches of the RGB images of the training split) or a folder of images.
    backgrounds: list[str] = Field(["textures", "dataset"], min_length=1)
    epoch_size: int = Field(3200, ge=1)  # crops per epoch (an epoch = one checkpoint)


class DataConfig(StrictConfig):
    """Crops of the training instances."""

    crop_size: int = Field(64, ge=16)  # px, the network input (paper: 64)
    box_scale: float = Field(1.2, gt=0)  # crop side / longer side of the visible box
    shift: float = Field(0.1, ge=0, le=0.5)  # training jitter of the crop centre, fraction of the side
    zoom: float = Field(0.15, ge=0, lt=1)  # training jitter of the crop side, relative
    min_visib_fract: float = Field(0.3, ge=0, le=1)  # instances less visible are not trained on
    min_px: int = Field(64, ge=1)  # visible pixels, likewise
    augment: Path | None = Path("configs/augment/default.yaml")  # null = no augmentation
    workers: int = Field(0, ge=0)  # DataLoader worker processes
    # Targets of symmetric objects, every source: "canonical" takes the representative of
    # the pose's symmetry class that faces the camera
    # (evaluation.geometry.symmetry.canonical_rotations), so primitive and keypoint targets
    # follow from the crop (online: rendered at it; dataset: the primitives rasterized
    # again at it, in the crop's camera); "raw" keeps the pose (online: as sampled;
    # dataset: the GT pose and its primitive images on disk; the paper's).
    symmetry: Literal["canonical", "raw"] = "canonical"
    # Where crops come from: "dataset" (the BOP split of --dataset: rendered, or real after
    # `datagen primitives`), "online" (rendered on the fly, see OnlineConfig) or "mix"
    # (a fraction `mix` of every batch online, the rest from the dataset).
    source: Literal["dataset", "online", "mix"] = "dataset"
    mix: float = Field(0.5, ge=0, le=1)
    online: OnlineConfig = OnlineConfig()

    @model_validator(mode="before")
    @classmethod
    def _symmetry_moved(cls, v: object) -> object:
        """Run folders made before ``symmetry`` applied to every source hold
        ``online.symmetry``; it read as that source's targets, the dataset's were raw."""
        if isinstance(v, dict) and isinstance(v.get("online"), dict) and "symmetry" in v["online"]:
            online = dict(v["online"])
            old = online.pop("symmetry")
            v = {"symmetry": "raw" if v.get("source", "dataset") == "dataset" else old, **v, "online": online}
        return v


class NetConfig(StrictConfig):
    """Network sizes (paper: width 64, code 128)."""

    width: int = Field(64, ge=4)
    code_dim: int = Field(128, ge=8)
    detach_primitives: bool = False  # keypoint net input: predicted primitives without gradient to them
    skips: bool = False  # U-Net skips from the crop encoder into the primitive decoder (not the paper's)
    # What the sigma head reads: "features" (the paper's: the keypoint net's features) or
    # "primitives" (model.nets.SigmaNet: the predicted primitive images and their entropy)
    sigma_input: Literal["features", "primitives"] = "features"
    # Keypoint head: "fc" (the paper's regression from pooled features) or "voting" (every
    # cell of a 16x16 map votes for each keypoint; model.nets.KeypointNet)
    keypoint_head: Literal["fc", "voting"] = "fc"
    weights: Path | None = None  # optional local state dict of the pose network to start from


class SigmaFitConfig(StrictConfig):
    """The sigma head fit after the last epoch on the frozen network (:mod:`model.sigma_fit`):
    ``crops`` fresh online renders (0 = no fit), ``epochs`` passes over them, Adam at ``lr``."""

    crops: int = Field(0, ge=0)
    epochs: int = Field(30, ge=1)
    lr: float = Field(1e-3, gt=0)
    batch_size: int = Field(32, ge=1)


class TrainConfig(StrictConfig):
    """Pose network training (Adam)."""

    epochs: int = Field(220, ge=1)
    batch_size: int = Field(100, ge=1)
    lr: float = Field(1e-4, gt=0)
    betas: Range = (0.9, 0.999)
    weight_decay: float = Field(0.0, ge=0)
    lambda_rec: float = Field(1.0, ge=0)  # L_P
    rec_loss: Literal["paper", "bce"] = "paper"  # L_R of PrimA6D, or per-pixel binary cross-entropy
    rec_fg_weight: float = Field(1.0, gt=0)  # bce: weight of the primitive's pixels (background 1)
    lambda_adv: float = Field(0.01, ge=0)  # L_G (0 = no discriminator)
    lambda_kp: float = Field(0.1, ge=0)  # keypoint NLL
    # Keypoint NLL (paper eq. 3): e = error in crop px / kp_scale, sigma = exp(xi) = the mean
    # squared e per coordinate at the optimum. 1 = crop px, as the authors' code (sigma_o 0.4
    # then means an RMS error of ~0.6 px).
    kp_scale: float = Field(1.0, gt=0)
    kp_beta: float = Field(0.0, ge=0, le=1)  # beta-NLL weighting (0 = the exact NLL; same optimal sigma)
    # Probability per batch that the keypoint net reads the GT primitives instead of the
    # predicted ones (teacher forcing; 0 = the paper's joint training). Early predicted
    # primitives are noise, so the keypoint net learns nothing from them until they improve.
    teacher_forcing: float = Field(0.0, ge=0, le=1)
    sigma_on_forced: bool = True  # False: sigma does not learn from teacher-forced batches
    lr_schedule: Literal["constant", "cosine"] = "constant"  # cosine: lr -> 0 over all steps
    # Wall-clock budget of one object's epochs (minutes; None = `epochs` alone): training
    # stops at the first step past it or after `epochs`, whichever comes first, and the
    # cosine schedule runs over the larger of the time and step fractions, so a run ends
    # annealed at any machine speed. The sigma fit and the calibration come after, uncounted.
    max_minutes: float | None = Field(None, gt=0)
    # Starts: train `starts` seeds (seed, seed + 1, ...) for the first `start_fraction` of the
    # schedule each, keep the one whose keypoint error on its last training crops is lowest
    # (the online crops are never seen twice, so this is a held-out figure) and continue it.
    # Seeds differ more than any recipe change measured (docs/model.md, "The seed decides");
    # the starts cost (starts - 1) * start_fraction of the run's time or steps.
    starts: int = Field(1, ge=1)
    start_fraction: float = Field(0.15, gt=0, lt=1)
    max_samples: int | None = Field(None, ge=1)  # cap on training crops per object (None = all)
    # Held-out crops on which sigma_o is calibrated after the last epoch and stored with the
    # weights (model.calibrate; 0 = none: `model predict` then defaults to 0.4): online
    # renders, or at most this many GT instances of calibrate_split (null = the training
    # split, refused when data.source trains on that split's crops)
    calibrate: int = Field(0, ge=0)
    calibrate_on: Literal["online", "dataset"] = "online"
    calibrate_split: str | None = None
    sigma_fit: SigmaFitConfig = SigmaFitConfig()  # runs before the calibration
    seed: int = 0


class SegConfig(StrictConfig):
    """Segmentation network training (Adam); images resized to width x height."""

    enabled: bool = True
    epochs: int = Field(50, ge=1)
    batch_size: int = Field(10, ge=1)
    lr: float = Field(1e-4, gt=0)
    width: int = Field(640, ge=32, multiple_of=32)  # px of the network input
    height: int = Field(480, ge=32, multiple_of=32)
    net_width: int = Field(64, ge=4)
    min_area: int = Field(20, ge=1)  # px (at the dataset's resolution) of a detection
    seed: int = 0


class ModelConfig(StrictConfig):
    """The whole model configuration."""

    data: DataConfig = DataConfig()
    net: NetConfig = NetConfig()
    train: TrainConfig = TrainConfig()
    seg: SegConfig = SegConfig()


def load_config(path: str | Path | None, **overrides: object) -> ModelConfig:
    """Read and validate a model YAML config, then apply dotted overrides.

    Args:
        path: the YAML file; None for the defaults (the paper's settings).
        **overrides: dotted keys such as ``{"train.epochs": 3}``.

    Returns:
        The validated configuration.

    Raises:
        ConfigError: naming the file and the field.
    """
    return load_yaml(ModelConfig, path, **overrides)
