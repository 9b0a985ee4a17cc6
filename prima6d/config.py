"""Validated configuration of ``prima6d demo`` (pydantic), read from ``configs/demo/*.yaml``.

Every stage runs one of the toolkit's CLIs; the paths here are those CLIs' own configs
(relative paths are taken from the working directory, as by the CLIs).
An invalid file fails with one line naming the file and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from evaluation.geometry.primitive import SIGMA_ICP, SIGMA_O
from model.config import POSE_FIT
from prima6d_common.config import ConfigError, StrictConfig, load_yaml

__all__ = ["ConfigError", "DemoConfig", "load_config"]


class TrainData(StrictConfig):
    """Training images (``datagen render``, split train_pbr)."""

    datagen: Path = Path("configs/datagen/demo-train.yaml")
    scenes: int = Field(40, ge=1)
    images_per_scene: int | None = Field(None, ge=1)  # None = the datagen config's
    seed: int = 0


class Scans(StrictConfig):
    """Robot-arm scan sequences (``datagen scan``, split test)."""

    datagen: Path = Path("configs/datagen/demo-train.yaml")
    scenes: int = Field(2, ge=1)
    frames: int = Field(12, ge=2)
    seed: int = 1000  # apart from the training scenes' seeds


class Calibration(TrainData):
    """Held-out path-traced images (``datagen render``, split val_pbr, before training) on
    which ``model train`` calibrates sigma_o (``train.calibrate_on=dataset``,
    ``train.calibrate_split=val_pbr``): images that training never saw, not even as
    background patches, and as many as the threshold needs. ``scenes`` 0: no such stage;
    the model config says where sigma_o is calibrated."""

    scenes: int = Field(0, ge=0)
    seed: int = 2000  # apart from the training scenes' and the scans' seeds
    crops: int | None = Field(None, ge=1)  # at most (train.calibrate); None = the model config's


class Model(StrictConfig):
    """``model train`` and ``model predict``."""

    config: Path = Path("configs/model/tiny.yaml")
    epochs: int | None = Field(None, ge=1)  # None = the model config's
    set: list[str] = Field(default_factory=list)  # overrides of the model config, KEY=VALUE (model train --set)
    # gt: boxes of the GT visible masks (the segnet is not trained); segnet: train it and detect with it
    detections: Literal["gt", "segnet"] = "gt"
    # Algorithm 1: an axis is valid when sigma < sigma_o; null = the threshold calibrated at
    # training and stored with the weights (train.calibrate), else the paper's 0.4
    sigma_o: float | None = Field(SIGMA_O, ge=0)
    sigma_icp: float = Field(SIGMA_ICP, ge=0)  # ICP only when ||sigma_valid|| < sigma_icp
    # box: PnP, then the pose that fits the keypoints and fills the box; pnp: PnP alone (paper)
    fit: Literal["box", "pnp"] = POSE_FIT


class Evaluate(StrictConfig):
    """``evaluate`` of every result file."""

    metrics: str = "bop,add,auc"
    workers: int = Field(1, ge=0)


class DemoConfig(StrictConfig):
    """The whole demo: objects, data, model, slam, evaluation."""

    objects: list[int] = Field([10, 5], min_length=1)  # built-in object ids
    train: TrainData = TrainData()
    scans: Scans = Scans()
    calibration: Calibration = Calibration()
    model: Model = Model()
    slam: Path = Path("configs/slam/default.yaml")
    evaluate: Evaluate = Evaluate()
    width: int | None = Field(None, ge=16)  # image size of train and scan renders (None = datagen's)
    height: int | None = Field(None, ge=16)
    spp: int | None = Field(None, ge=1)


def load_config(path: str | Path | None, **overrides: object) -> DemoConfig:
    """A demo config: :func:`prima6d_common.config.load_yaml` of :class:`DemoConfig`
    (``path`` None for the defaults; dotted ``overrides`` such as ``{"model.epochs": 2}``;
    ConfigError in one line naming the file and the field)."""
    return load_yaml(DemoConfig, path, **overrides)
