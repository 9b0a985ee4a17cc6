"""Validated model configuration (pydantic), read from ``configs/model/*.yaml``.

Sections: ``data`` (crops, jitter, augmentation), ``net`` (widths), ``train`` (the pose
network, one per object), ``seg`` (the segmentation network, one per dataset).
An invalid file fails with one line naming the file and the field.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from datagen.config import Range
from prima6d_common.config import ConfigError, StrictConfig, load_yaml

__all__ = ["ConfigError", "DataConfig", "ModelConfig", "NetConfig", "SegConfig", "TrainConfig", "load_config"]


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


class NetConfig(StrictConfig):
    """Network sizes (paper: width 64, code 128)."""

    width: int = Field(64, ge=4)
    code_dim: int = Field(128, ge=8)
    detach_primitives: bool = False  # keypoint net input: predicted primitives without gradient to them
    weights: Path | None = None  # optional local state dict of the pose network to start from


class TrainConfig(StrictConfig):
    """Pose network training (Adam)."""

    epochs: int = Field(220, ge=1)
    batch_size: int = Field(100, ge=1)
    lr: float = Field(1e-4, gt=0)
    betas: Range = (0.9, 0.999)
    weight_decay: float = Field(0.0, ge=0)
    lambda_rec: float = Field(1.0, ge=0)  # L_P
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
    max_samples: int | None = Field(None, ge=1)  # cap on training crops per object (None = all)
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
    """Read and validate a model YAML config (None = defaults, the paper's settings), then
    apply dotted overrides such as ``{"train.epochs": 3}``. Errors: ConfigError."""
    return load_yaml(ModelConfig, path, **overrides)
