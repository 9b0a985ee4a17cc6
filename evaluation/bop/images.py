"""Image files of a BOP scene folder.

rgb/IMID.png|jpg (uint8 RGB), depth/IMID.png (uint16; value x depth_scale = mm),
mask/IMID_GTID.png and mask_visib/IMID_GTID.png (0/255), and this project's
primitive_x|y|z/IMID_GTID.png (uint8 RGB, full frame, black where absent) and
depth_exr/IMID.exr (float32 z in mm, unquantized).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .atomic import atomic_path
from .validate import FormatError

#: Folders of per-instance images (IMID_GTID.png).
INSTANCE_KINDS = ("mask", "mask_visib", "primitive_x", "primitive_y", "primitive_z")
#: Folders of per-image images (IMID.ext).
IMAGE_KINDS = ("rgb", "depth", "depth_exr", "gray")


def image_path(scene_dir: str | Path, kind: str, im_id: int, gt_id: int | None = None,
               ext: str | None = None) -> Path:
    """Path of an image of ``kind`` in a scene folder.

    Args:
        scene_dir: the scene folder.
        kind: an IMAGE_KINDS or INSTANCE_KINDS folder name.
        im_id: image id.
        gt_id: GT instance index; needed by the per-instance kinds (mask, mask_visib,
            primitive_x|y|z).
        ext: file extension without the dot; None: ``exr`` for depth_exr, for rgb / gray
            an existing ``.png``, ``.jpg``, ``.jpeg`` or ``.tif`` (png when none exists),
            else ``png``.

    Returns:
        ``SCENE/KIND/IMID.ext`` or ``SCENE/KIND/IMID_GTID.ext`` (6-digit ids).

    Raises:
        ValueError: a per-instance kind without ``gt_id``.
    """
    scene_dir = Path(scene_dir)
    if kind in INSTANCE_KINDS:
        if gt_id is None:
            raise ValueError(f"{kind} images are per instance: give gt_id")
        return scene_dir / kind / f"{im_id:06d}_{gt_id:06d}.{ext or 'png'}"
    if ext is None:
        if kind == "depth_exr":
            ext = "exr"
        elif kind in ("rgb", "gray"):
            for e in ("png", "jpg", "jpeg", "tif"):
                p = scene_dir / kind / f"{im_id:06d}.{e}"
                if p.exists():
                    return p
            ext = "png"
        else:
            ext = "png"
    return scene_dir / kind / f"{im_id:06d}.{ext}"


def _read(path: Path, flags: int) -> np.ndarray:
    if not path.is_file():
        raise FormatError(path, None, "image file not found")
    im = cv2.imread(str(path), flags)
    if im is None:
        raise FormatError(path, None, "unreadable or corrupt image")
    return im


def _write(path: Path, im: np.ndarray, params: list[int] | None = None) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), im, params or []):
            raise OSError(f"{path}: could not write image")


def read_rgb(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB (grey images are expanded to 3 channels)."""
    im = _read(Path(path), cv2.IMREAD_COLOR)
    return cv2.cvtColor(im, cv2.COLOR_BGR2RGB)


def write_rgb(path: str | Path, im: np.ndarray, jpg_quality: int = 95) -> None:
    """Write (H, W, 3) uint8 RGB as PNG or JPEG (by suffix), atomically."""
    im = np.asarray(im)
    if im.dtype != np.uint8 or im.ndim != 3 or im.shape[2] != 3:
        raise ValueError(f"{path}: expected (H, W, 3) uint8, got {im.shape} {im.dtype}")
    path = Path(path)
    params = [cv2.IMWRITE_JPEG_QUALITY, jpg_quality] if path.suffix.lower() in (".jpg", ".jpeg") else \
        [cv2.IMWRITE_PNG_COMPRESSION, 3]
    _write(path, cv2.cvtColor(im, cv2.COLOR_RGB2BGR), params)


def read_depth(path: str | Path, depth_scale: float = 1.0) -> np.ndarray:
    """Read a BOP depth PNG.

    Args:
        path: the PNG (single channel, 16 or 8 bit).
        depth_scale: mm per raw unit (the scene camera's ``depth_scale``).

    Returns:
        (H, W) float32 depth in mm (raw x depth_scale); 0 = no measurement.

    Raises:
        FormatError: missing, unreadable or not single-channel.
    """
    path = Path(path)
    raw = _read(path, cv2.IMREAD_UNCHANGED)
    if raw.ndim != 2 or raw.dtype not in (np.uint16, np.uint8):
        raise FormatError(path, None, f"expected a single-channel 16-bit depth PNG, got {raw.shape} {raw.dtype}")
    return raw.astype(np.float32) * np.float32(depth_scale)


def write_depth(path: str | Path, depth_mm: np.ndarray, depth_scale: float = 1.0) -> None:
    """Write depth as a uint16 PNG of round(depth / depth_scale), atomically.

    Args:
        path: the PNG.
        depth_mm: (H, W) depth, mm.
        depth_scale: mm per raw unit.

    Raises:
        ValueError: depth not (H, W), negative, non-finite or beyond uint16.
    """
    d = np.asarray(depth_mm, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"{path}: depth must be (H, W), got {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ValueError(f"{path}: depth must be finite and >= 0")
    raw = np.round(d / depth_scale)
    if raw.max(initial=0) > 65535:
        raise ValueError(f"{path}: depth {d.max():.1f} mm overflows uint16 at depth_scale {depth_scale}")
    _write(Path(path), raw.astype(np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 3])


def read_mask(path: str | Path) -> np.ndarray:
    """(H, W) bool mask (any non-zero pixel is set)."""
    im = _read(Path(path), cv2.IMREAD_UNCHANGED)
    if im.ndim == 3:
        im = im.max(axis=2)
    return im > 0


def write_mask(path: str | Path, mask: np.ndarray) -> None:
    """Write an (H, W) bool mask as a 0/255 uint8 PNG, atomically."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"{path}: mask must be (H, W), got {m.shape}")
    _write(Path(path), np.where(m, 255, 0).astype(np.uint8), [cv2.IMWRITE_PNG_COMPRESSION, 3])


def read_primitive(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB rotation-axis primitive image."""
    return read_rgb(path)


def write_primitive(path: str | Path, im: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB primitive image as PNG, atomically."""
    write_rgb(path, im)


def read_depth_exr(path: str | Path) -> np.ndarray:
    """(H, W) float32 z in mm from a single-channel OpenEXR file (channel ``Z``)."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "image file not found")
    try:
        with OpenEXR.File(str(path)) as f:
            ch = f.channels()
            name = "Z" if "Z" in ch else next(iter(ch))
            return np.asarray(ch[name].pixels, dtype=np.float32)
    except Exception as e:
        raise FormatError(path, None, f"unreadable OpenEXR file ({e})") from None


def write_depth_exr(path: str | Path, depth_mm: np.ndarray) -> None:
    """Write (H, W) float32 z in mm as OpenEXR (channel ``Z``, ZIP), atomically."""
    import OpenEXR

    d = np.ascontiguousarray(depth_mm, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"{path}: depth must be (H, W), got {d.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, {"Z": d}) as f:
            f.write(str(tmp))
