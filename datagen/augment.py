"""Config-driven, imgaug-style photometric augmentation (online in the loader, offline on BOP data).

    cfg = load_config("configs/augment/default.yaml")    # or AugmentConfig(blur={"p": 1})
    aug = build(cfg)
    out = aug(image, mask, rng)                           # (H, W, 3) uint8 RGB

Every op is photometric: it changes pixel values only, never where things are. Masks, depth,
keypoints, primitive images and poses of the input therefore stay valid for the output (the
occluding patches hide object pixels without changing the labels, as in AAE / PrimA6D training;
use ``mask_visib`` from the data if visibility matters). Geometric augmentation (imgaug
``Affine``, crops, flips) belongs to the loader, which must transform the labels with it.

Ops run in a fixed order, each with its own probability ``p`` (all ``p`` default to 0, so
``AugmentConfig()`` is the identity): background, patches, dropout, colour, brightness,
multiply, contrast, gamma, blur, motion_blur, gauss_noise, iso_noise, jpeg. Intensities are in
uint8 units (0..255) unless a field says otherwise.

All randomness comes from the ``np.random.Generator`` passed to each call: the same generator
state gives the same output. The albumentations ops (HSV, blurs, noises, JPEG) are seeded per call
from that generator through ``BasicTransform.set_random_seed`` (albumentations 2.x draws from
its own per-transform ``random_generator``/``py_random``, not from numpy's global state).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal

import albumentations as A
import cv2
import numpy as np
from pydantic import AfterValidator, ConfigDict, Field

from prima6d_common.config import ConfigError, StrictConfig, load_yaml

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def _ordered(v: tuple) -> tuple:
    if v[0] > v[1]:
        raise ValueError(f"range low {v[0]} is above high {v[1]}")
    return v


def _frange(lo: float | None = None, hi: float | None = None, gt: float | None = None) -> Any:
    """A ``[low, high]`` float range type with bounds on both ends."""
    item = Annotated[float, Field(ge=lo, le=hi, gt=gt)]
    return Annotated[tuple[item, item], AfterValidator(_ordered)]


def _irange(lo: int, hi: int | None = None) -> Any:
    item = Annotated[int, Field(ge=lo, le=hi)]
    return Annotated[tuple[item, item], AfterValidator(_ordered)]


def _odd(v: tuple[int, int]) -> tuple[int, int]:
    if v[0] % 2 == 0 or v[1] % 2 == 0:
        raise ValueError(f"kernel sizes must be odd, got {list(v)}")
    return v


Prob = Annotated[float, Field(ge=0.0, le=1.0)]
U8 = Annotated[int, Field(ge=0, le=255)]
Fill = Literal["black", "colour", "noise"]


class _Op(StrictConfig):
    model_config = ConfigDict(use_attribute_docstrings=True)  # merged with StrictConfig's
    p: Prob = 0.0
    """Probability that the op is applied to an image."""


class ColourOp(_Op):
    """HSV shifts (albumentations ``HueSaturationValue``)."""

    hue: _frange(-180, 180) = (-10.0, 10.0)
    """Hue shift in OpenCV units (180 = full circle)."""
    saturation: _frange(-255, 255) = (-20.0, 20.0)
    value: _frange(-255, 255) = (-20.0, 20.0)


class BrightnessOp(_Op):
    """imgaug ``Add``: out = in + v."""

    add: _frange(-255, 255) = (-20.0, 20.0)
    per_channel: Prob = 0.0
    """Probability of drawing one v per channel instead of one for the image (imgaug)."""


class MultiplyOp(_Op):
    """imgaug ``Multiply``: out = in * f."""

    factor: _frange(0, 10) = (0.8, 1.2)
    per_channel: Prob = 0.0


class ContrastOp(_Op):
    """imgaug ``ContrastNormalization`` / ``LinearContrast``: out = 128 + alpha * (in - 128)."""

    alpha: _frange(0, 10) = (0.75, 1.33)
    per_channel: Prob = 0.0


class GammaOp(_Op):
    """out = 255 * (in / 255) ** gamma."""

    gamma: _frange(gt=0, hi=10) = (0.8, 1.25)


class BlurOp(_Op):
    """Gaussian blur (albumentations ``GaussianBlur``, kernel from sigma)."""

    sigma: _frange(0, 20) = (0.2, 1.0)


class MotionBlurOp(_Op):
    """Linear motion blur (albumentations ``MotionBlur``)."""

    kernel: Annotated[_irange(3, 63), AfterValidator(_odd)] = (3, 5)
    """Kernel size range in pixels, both odd."""


class GaussNoiseOp(_Op):
    """Additive Gaussian noise (albumentations ``GaussNoise``)."""

    std: _frange(0, 255) = (2.0, 8.0)
    """Standard deviation in intensity units."""
    per_channel: bool = True


class IsoNoiseOp(_Op):
    """Camera sensor noise (albumentations ``ISONoise``)."""

    colour_shift: _frange(0, 1) = (0.01, 0.05)
    """Hue shift range, as a fraction of the hue circle."""
    intensity: _frange(0, 10) = (0.1, 0.5)
    """Luminance noise strength."""


class JpegOp(_Op):
    """JPEG compression artefacts (albumentations ``ImageCompression``)."""

    quality: _irange(1, 100) = (50, 95)


class PatchesOp(_Op):
    """Random rectangles pasted over the object (or anywhere in the image)."""

    count: _irange(0, 1000) = (1, 3)
    size: _frange(gt=0, hi=1) = (0.1, 0.3)
    """Side lengths as a fraction of the object box (or image) sides, drawn per side."""
    relative_to: Literal["object", "image"] = "object"
    """``object``: size relative to the mask's box, centre inside it (image when no mask)."""
    fill: Fill = "colour"
    """``colour``: one random colour per patch; ``noise``: uniform noise; ``black``: 0."""


class DropoutOp(_Op):
    """imgaug ``CoarseDropout``: drop cells of a coarse grid laid over the image."""

    fraction: _frange(0, 1) = (0.1, 0.2)
    """Probability that a cell is dropped (imgaug ``p``)."""
    resolution: _frange(gt=0, hi=1) = (0.05, 0.1)
    """Grid size as a fraction of the image size (imgaug ``size_percent``), at least 3 cells."""
    fill: Fill = "black"


class BackgroundOp(_Op):
    """Replace the pixels outside the object mask (needs a mask; skipped when None)."""

    sources: list[Literal["colour", "noise", "images"]] = Field(default=["colour"], min_length=1)
    """Sources, one picked uniformly per application; a ``background`` passed to the call wins."""
    colour: tuple[U8, U8, U8] | None = None
    """Constant RGB colour for source ``colour``; None draws a random colour each time."""
    images: list[Path] = Field(default_factory=list)
    """Image files or folders of images for source ``images`` (relative to the cwd)."""


class AugmentConfig(StrictConfig):
    """The whole pipeline; an op left out is off. Unknown keys are errors."""

    model_config = ConfigDict(use_attribute_docstrings=True)  # merged with StrictConfig's
    background: BackgroundOp = BackgroundOp()
    patches: PatchesOp = PatchesOp()
    dropout: DropoutOp = DropoutOp()
    colour: ColourOp = ColourOp()
    brightness: BrightnessOp = BrightnessOp()
    multiply: MultiplyOp = MultiplyOp()
    contrast: ContrastOp = ContrastOp()
    gamma: GammaOp = GammaOp()
    blur: BlurOp = BlurOp()
    motion_blur: MotionBlurOp = MotionBlurOp()
    gauss_noise: GaussNoiseOp = GaussNoiseOp()
    iso_noise: IsoNoiseOp = IsoNoiseOp()
    jpeg: JpegOp = JpegOp()


def load_config(path: str | Path, **overrides: object) -> AugmentConfig:
    """Read an augmentation YAML with the project's strict loader (duplicate keys and
    unknown fields are errors); an empty file is the identity.

    Args:
        path: the YAML file.
        **overrides: dotted overrides applied after reading, such as ``{"blur.p": 0.5}``;
            None values are skipped.

    Returns:
        The validated config.

    Raises:
        ConfigError: (a ValueError) in one line naming the file and the field.
    """
    return load_yaml(AugmentConfig, path, **overrides)


# --------------------------------------------------------------------------- numpy ops

def _values(rng: np.random.Generator, rng_range: tuple[float, float], per_channel: float) -> np.ndarray:
    """imgaug-style parameter: one value, or with prob per_channel one per channel. (1|3,)"""
    n = 3 if per_channel > 0 and rng.random() < per_channel else 1
    return rng.uniform(rng_range[0], rng_range[1], size=n)


def _to_u8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def _fill(rng: np.random.Generator, kind: str, shape: tuple[int, int]) -> np.ndarray:
    """Fill pixels for a (h, w) region: (h, w, 3) uint8 (broadcastable for a colour)."""
    if kind == "noise":
        return rng.integers(0, 256, size=(*shape, 3), dtype=np.uint8)
    if kind == "colour":
        return np.broadcast_to(rng.integers(0, 256, size=3, dtype=np.uint8), (*shape, 3))
    return np.zeros((*shape, 3), np.uint8)


@functools.lru_cache(maxsize=64)
def _read_rgb(path: str) -> np.ndarray:
    im = cv2.imread(path, cv2.IMREAD_COLOR)
    if im is None:
        raise ValueError(f"{path}: cannot read background image")
    return cv2.cvtColor(im, cv2.COLOR_BGR2RGB)


def _random_crop(rng: np.random.Generator, src: np.ndarray, h: int, w: int) -> np.ndarray:
    """A random (h, w, 3) crop of src, upscaled first when src is smaller."""
    sh, sw = src.shape[:2]
    if sh < h or sw < w:
        s = max(h / sh, w / sw)
        src = cv2.resize(src, (max(w, round(sw * s)), max(h, round(sh * s))),
                         interpolation=cv2.INTER_LINEAR)
        sh, sw = src.shape[:2]
    y, x = int(rng.integers(0, sh - h + 1)), int(rng.integers(0, sw - w + 1))
    return src[y:y + h, x:x + w]


def _object_box(mask: np.ndarray | None, h: int, w: int) -> tuple[int, int, int, int]:
    """(y0, x0, y1, x1) of the mask's True pixels (exclusive end), or the image."""
    if mask is not None and mask.any():
        ys, xs = np.nonzero(mask.any(1))[0], np.nonzero(mask.any(0))[0]
        return int(ys[0]), int(xs[0]), int(ys[-1]) + 1, int(xs[-1]) + 1
    return 0, 0, h, w


def _lut_apply(img: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Apply a lookup table: lut (1, 256) for all channels or (3, 256) one per channel, uint8."""
    table = np.ascontiguousarray(lut[0] if lut.shape[0] == 1 else lut.T.reshape(256, 1, 3))
    return cv2.LUT(img, table)


_LEVELS = np.arange(256, dtype=np.float64)


# --------------------------------------------------------------------------- the augmenter

Step = Callable[[np.ndarray, "np.ndarray | None", np.random.Generator, "np.ndarray | None"], np.ndarray]


class Augmenter:
    """A built pipeline; see :func:`build`. Not thread-safe (the albumentations ops keep their
    seeded state between calls): build one per thread; DataLoader worker processes are fine."""

    def __init__(self, cfg: AugmentConfig, background_files: list[Path]) -> None:
        self.cfg = cfg
        self.background_files = background_files
        self._steps: list[tuple[str, float, Step]] = []
        c = cfg
        self._add("background", c.background.p, self._background)
        self._add("patches", c.patches.p, self._patches)
        self._add("dropout", c.dropout.p, self._dropout)
        self._add("colour", c.colour.p, self._album(A.HueSaturationValue(
            hue_shift_limit=c.colour.hue, sat_shift_limit=c.colour.saturation,
            val_shift_limit=c.colour.value, p=1.0)))
        self._add("brightness", c.brightness.p, self._brightness)
        self._add("multiply", c.multiply.p, self._multiply)
        self._add("contrast", c.contrast.p, self._contrast)
        self._add("gamma", c.gamma.p, self._gamma)
        self._add("blur", c.blur.p, self._album(A.GaussianBlur(
            blur_limit=0, sigma_limit=c.blur.sigma, p=1.0)))
        self._add("motion_blur", c.motion_blur.p, self._album(A.MotionBlur(
            blur_limit=c.motion_blur.kernel, p=1.0)))
        self._add("gauss_noise", c.gauss_noise.p, self._album(A.GaussNoise(
            std_range=(c.gauss_noise.std[0] / 255, c.gauss_noise.std[1] / 255),
            per_channel=c.gauss_noise.per_channel, p=1.0)))
        self._add("iso_noise", c.iso_noise.p, self._album(A.ISONoise(
            color_shift=c.iso_noise.colour_shift, intensity=c.iso_noise.intensity, p=1.0)))
        self._add("jpeg", c.jpeg.p, self._album(A.ImageCompression(
            compression_type="jpeg", quality_range=c.jpeg.quality, p=1.0)))

    def _add(self, name: str, p: float, fn: Step) -> None:
        if p > 0:
            self._steps.append((name, p, fn))

    @property
    def ops(self) -> list[str]:
        """Names of the active ops (p > 0), in the order they run."""
        return [name for name, _, _ in self._steps]

    def __call__(self, image: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                 background: np.ndarray | None = None) -> np.ndarray:
        """Augment one image.

        Args:
            image: (H, W, 3) uint8 RGB (not modified).
            mask: (H, W), True (nonzero) on the object, or None (background replacement is
                then skipped and patches are placed in the whole image).
            rng: the only source of randomness.
            background: optional (H, W, 3) uint8 image used by the background op instead of
                its configured sources.

        Returns:
            A new (H, W, 3) uint8 RGB image.

        Raises:
            ValueError: ``image``, ``mask`` or ``background`` has the wrong shape or dtype.
        """
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
        if mask is not None:
            if mask.shape != image.shape[:2]:
                raise ValueError(f"mask must be {image.shape[:2]}, got {mask.shape}")
            mask = mask.astype(bool, copy=False)
        if background is not None and (background.shape != image.shape or background.dtype != np.uint8):
            raise ValueError(f"background must be {image.shape} uint8, got {background.shape} "
                             f"{background.dtype}")
        out = np.array(image, copy=True)
        for _, p, fn in self._steps:
            if rng.random() < p:
                out = fn(out, mask, rng, background)
        return np.ascontiguousarray(out)

    # ---- ops: (image, mask, rng, background) -> image
    @staticmethod
    def _album(t: A.ImageOnlyTransform) -> Step:
        def step(img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                 bg: np.ndarray | None) -> np.ndarray:
            t.set_random_seed(int(rng.integers(0, 2**32)))
            return t(image=img)["image"]
        return step

    def _background(self, img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                    bg: np.ndarray | None) -> np.ndarray:
        if mask is None:
            return img
        h, w = img.shape[:2]
        if bg is None:
            c = self.cfg.background
            src = c.sources[int(rng.integers(len(c.sources)))] if len(c.sources) > 1 else c.sources[0]
            if src == "images":
                f = self.background_files[int(rng.integers(len(self.background_files)))]
                bg = _random_crop(rng, _read_rgb(str(f)), h, w)
            elif src == "colour" and c.colour is not None:
                bg = np.broadcast_to(np.array(c.colour, np.uint8), img.shape)
            else:
                bg = _fill(rng, src, (h, w))
        return np.where(mask[..., None], img, bg)

    def _patches(self, img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                 bg: np.ndarray | None) -> np.ndarray:
        c = self.cfg.patches
        h, w = img.shape[:2]
        y0, x0, y1, x1 = _object_box(mask if c.relative_to == "object" else None, h, w)
        out = img.copy()
        for _ in range(int(rng.integers(c.count[0], c.count[1] + 1))):
            ph = max(1, round(rng.uniform(*c.size) * (y1 - y0)))
            pw = max(1, round(rng.uniform(*c.size) * (x1 - x0)))
            cy, cx = rng.uniform(y0, y1), rng.uniform(x0, x1)
            ya, xa = max(0, round(cy - ph / 2)), max(0, round(cx - pw / 2))
            yb, xb = min(h, ya + ph), min(w, xa + pw)
            if yb > ya and xb > xa:
                out[ya:yb, xa:xb] = _fill(rng, c.fill, (yb - ya, xb - xa))
        return out

    def _dropout(self, img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                 bg: np.ndarray | None) -> np.ndarray:
        c = self.cfg.dropout
        h, w = img.shape[:2]
        res = rng.uniform(*c.resolution)
        gh, gw = max(3, round(h * res)), max(3, round(w * res))
        cells = (rng.random((gh, gw)) < rng.uniform(*c.fraction)).astype(np.uint8)
        drop = cv2.resize(cells, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
        return np.where(drop[..., None], _fill(rng, c.fill, (h, w)), img)

    def _brightness(self, img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                    bg: np.ndarray | None) -> np.ndarray:
        v = _values(rng, self.cfg.brightness.add, self.cfg.brightness.per_channel)
        return _lut_apply(img, _to_u8(_LEVELS[None] + v[:, None]))

    def _multiply(self, img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                  bg: np.ndarray | None) -> np.ndarray:
        f = _values(rng, self.cfg.multiply.factor, self.cfg.multiply.per_channel)
        return _lut_apply(img, _to_u8(_LEVELS[None] * f[:, None]))

    def _contrast(self, img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
                  bg: np.ndarray | None) -> np.ndarray:
        a = _values(rng, self.cfg.contrast.alpha, self.cfg.contrast.per_channel)
        return _lut_apply(img, _to_u8(128 + a[:, None] * (_LEVELS[None] - 128)))

    def _gamma(self, img: np.ndarray, mask: np.ndarray | None, rng: np.random.Generator,
               bg: np.ndarray | None) -> np.ndarray:
        g = rng.uniform(*self.cfg.gamma.gamma)
        return _lut_apply(img, _to_u8(255 * (_LEVELS[None] / 255) ** g))


def _expand_images(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            files += sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        elif p.is_file():
            files.append(p)
        else:
            raise ConfigError(f"background image path {p} does not exist")
    return files


def build(cfg: AugmentConfig) -> Augmenter:
    """Build the pipeline.

    Raises:
        ConfigError: (a ValueError) when a ``background.images`` path does not exist, or
            background source ``images`` is on and has no files.
    """
    bg = cfg.background
    files = _expand_images(list(bg.images))
    if bg.p > 0 and "images" in bg.sources and not files:
        raise ConfigError("background source 'images' needs at least one image in "
                          "background.images")
    return Augmenter(cfg, files)
