"""Validated datagen configuration (pydantic), read from ``configs/datagen/*.yaml``.

Every length is in mm, every angle in degrees (user-facing), ranges are [min, max].
An invalid file fails with one line naming the file and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, Field

from prima6d_common.config import ConfigError, StrictConfig, load_yaml  # noqa: F401  (ConfigError re-exported)


def _ordered(v: tuple) -> tuple:
    if v[0] > v[1]:
        raise ValueError(f"min {v[0]} > max {v[1]}")
    return v


Range = Annotated[tuple[float, float], AfterValidator(_ordered)]  # [min, max]
IntRange = Annotated[tuple[int, int], AfterValidator(_ordered)]




class CameraConfig(StrictConfig):
    """Intrinsics (from ``bop_camera`` = a BOP camera.json, else width/height/fx) and
    the shell on which cameras are sampled around the objects."""

    width: int | None = Field(None, ge=16, le=8192)  # px; default 640, or that of bop_camera
    height: int | None = Field(None, ge=16, le=8192)  # px; default 480, or that of bop_camera
    fx: float = Field(572.4, gt=0)  # px at 640 wide; fy = fx (Mitsuba's pinhole has square pixels)
    cx: float | None = None  # px, default width / 2
    cy: float | None = None
    bop_camera: Path | None = None  # a BOP camera.json giving fx, cx, cy and the size (fy := fx)
    distance: Range = (400.0, 900.0)  # mm from the look-at point
    elevation: Range = (20.0, 80.0)  # deg above the floor
    inplane: Range = (-30.0, 30.0)  # deg about the optical axis
    look_at_jitter: float = Field(40.0, ge=0)  # mm around the objects' centroid


class ObjectsConfig(StrictConfig):
    """Scene composition."""

    per_scene: IntRange = (3, 8)  # object instances per scene
    max_instances: int = Field(2, ge=1)  # of one object id in a scene (T-LESS has several)
    distractors: IntRange = (0, 3)  # random boxes, cylinders and spheres (not annotated)
    distractor_size: Range = (30.0, 90.0)  # mm
    area_radius: float = Field(220.0, gt=0)  # mm, radius of the floor disc the objects stand on
    gap: float = Field(4.0, ge=0)  # mm between footprints


class LightConfig(StrictConfig):
    area_lights: IntRange = (1, 3)
    area_size: Range = (150.0, 500.0)  # mm side of each square emitter
    area_height: Range = (700.0, 1500.0)  # mm above the floor
    area_radiance: Range = (10.0, 60.0)  # W sr^-1 m^-2 per colour channel (linear RGB)
    env_radiance: Range = (0.1, 0.8)
    tint: float = Field(0.15, ge=0, le=1)  # max. relative colour deviation of a light


class MaterialConfig(StrictConfig):
    """Textureless parts: grey plastic with random roughness, specular and a slight tint."""

    grey: Range = (0.25, 0.85)
    tint: float = Field(0.08, ge=0, le=1)
    roughness: Range = (0.15, 0.8)
    specular: Range = (0.2, 0.8)
    metallic: Range = (0.0, 0.1)


class RoomConfig(StrictConfig):
    floor_size: float = Field(3000.0, gt=0)  # mm side of the square floor
    wall_height: float = Field(1500.0, gt=0)
    walls: bool = True
    texture_size: int = Field(256, ge=8, le=4096)  # px of the procedural textures
    texture_scale: Range = (300.0, 1500.0)  # mm covered by one texture tile


class RenderConfig(StrictConfig):
    # Defaults chosen by benchmarks/datagen_quality.py (640 x 480, 2 cores): multijitter 4 spp
    # denoised reaches 41.7 dB in 3.2 s per image with labels, raw independent 64 spp 34.9 dB in 16 s.
    spp: int = Field(4, ge=1)
    # Mitsuba's sample generator; stratified and multijitter round spp up to a square,
    # orthogonal to the square of a prime, ldsampler to a power of 4
    sampler: Literal["independent", "stratified", "multijitter", "ldsampler", "orthogonal"] = "multijitter"
    denoise: bool | Literal["auto"] = True  # OIDN on colour + albedo + normal (datagen.denoise)
    denoise_quality: Literal["high", "balanced", "fast"] = "high"  # OIDN's filter quality
    max_depth: int = Field(6, ge=1)  # path length; a closed room keeps every path bouncing to it
    # Share of next-event (light) samples given to the environment, against 1 for the area
    # lights (Mitsuba's sampling_weight; unbiased for any value, as BSDF sampling still finds
    # it). None: 0 in a closed room, whose walls block most environment directions (sampled
    # uniformly over the sphere), 1 without walls. benchmarks/datagen_quality.py: 0 gives
    # +3.0 dB raw at 16 spp in the default room.
    env_sampling_weight: float | None = Field(None, ge=0)
    rr_depth: int = Field(5, ge=1)  # Russian roulette from this depth (Mitsuba's default 5; 2 is ~1.7x faster)
    variant: str = "auto"  # auto: cuda_ad_rgb on a GPU, llvm_ad_rgb with libLLVM, else scalar_rgb


class NoiseConfig(StrictConfig):
    """Depth-sensor noise (stored separately in depth_noisy/): axial sigma = a + b (z / 1 m)^2,
    dropout at depth edges, quantization to ``quantum`` mm."""

    enabled: bool = False
    sigma_a: float = Field(1.0, ge=0)  # mm
    sigma_b: float = Field(2.0, ge=0)  # mm at 1 m
    edge_threshold: float = Field(20.0, gt=0)  # mm depth jump between neighbours
    edge_dropout: float = Field(0.5, ge=0, le=1)  # probability to drop an edge pixel
    quantum: float = Field(1.0, gt=0)  # mm


class LabelsConfig(StrictConfig):
    primitives: bool = True
    depth_exr: bool = True
    depth_scale: float = Field(0.1, gt=0)  # depth PNG value x depth_scale = mm (BOP PBR: 0.1)
    rgb_format: str = Field("jpg", pattern="^(jpg|png)$")
    noise: NoiseConfig = NoiseConfig()


class ScanConfig(StrictConfig):
    """Robot-arm scan sequences (``datagen scan``): a Franka Panda with a camera on its
    flange looks at the objects on the table in front of it. World = robot base (z up,
    table surface at z = 0)."""

    table_centre: tuple[float, float] = (550.0, 0.0)  # mm, xy of the objects' centre in the base frame
    waypoints: int = Field(4, ge=2)  # camera viewpoints the joint trajectory passes through
    distance: Range = (350.0, 550.0)  # mm from the objects' centroid
    elevation: Range = (40.0, 75.0)  # deg
    azimuth_span: float = Field(100.0, gt=0, le=360)  # deg around the direction from the objects to the base
    hand_eye_t: tuple[float, float, float] = (0.0, 60.0, 50.0)  # mm, camera origin in the flange frame
    hand_eye_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # deg, camera axes in the flange frame (xyz Euler)
    ik_restarts: int = Field(8, ge=0)


class DatagenConfig(StrictConfig):
    """The whole datagen configuration."""

    images_per_scene: int = Field(25, ge=1)
    camera: CameraConfig = CameraConfig()
    objects: ObjectsConfig = ObjectsConfig()
    lights: LightConfig = LightConfig()
    materials: MaterialConfig = MaterialConfig()
    room: RoomConfig = RoomConfig()
    render: RenderConfig = RenderConfig()
    labels: LabelsConfig = LabelsConfig()
    scan: ScanConfig = ScanConfig()


def load_config(path: str | Path | None, **overrides: object) -> DatagenConfig:
    """A datagen config: :func:`prima6d_common.config.load_yaml` of :class:`DatagenConfig`
    (``path`` None for the defaults; dotted ``overrides`` such as ``{"render.spp": 16}``;
    ConfigError in one line naming the file and the field)."""
    return load_yaml(DatagenConfig, path, **overrides)
