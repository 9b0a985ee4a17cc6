"""Square object crops: boxes, image warps and keypoint mapping.

Coordinates are those of projection (OpenCV ``K``): pixel ``(x, y)`` covers
``[x, x + 1] x [y, y + 1]`` and a point ``X`` projects to ``u = fx X / Z + cx``; the
project's rasterizer samples pixel ``(x, y)`` at ``(x + 0.5, y + 0.5)`` in this system,
so labels, crops and keypoints agree to the sub-pixel. A crop is the square
``[u0, u0 + side] x [v0, v0 + side]`` (px of the full image) resampled to
``size x size``; a full-image point ``u`` maps to crop pixel ``c = (u - u0) * size / side``.
"""

from __future__ import annotations

import cv2
import numpy as np

#: Crop side = this factor x the longer side of the visible box (the object plus context).
BOX_SCALE = 1.2


def crop_box(bbox_xywh: tuple[float, float, float, float] | np.ndarray, scale: float = BOX_SCALE,
             rng: np.random.Generator | None = None, shift: float = 0.0, zoom: float = 0.0
             ) -> np.ndarray:
    """Square crop around a BOP box.

    Args:
        bbox_xywh: the box ``(x, y, w, h)``, px.
        scale: side = scale x max(w, h) (at least 1 px).
        rng: with it, the centre moves by up to ``shift`` x side in each direction and
            the side is multiplied by a factor in ``[1 - zoom, 1 + zoom]`` (training
            jitter); without, the crop is centred.
        shift: the largest centre shift, a fraction of the side.
        zoom: the largest relative change of the side.

    Returns:
        ``(u0, v0, side)``, px.
    """
    x, y, w, h = (float(v) for v in bbox_xywh)
    cx, cy = x + 0.5 * w, y + 0.5 * h
    side = max(1.0, scale * max(w, h))
    if rng is not None:
        side *= 1.0 + rng.uniform(-zoom, zoom)
        cx += rng.uniform(-shift, shift) * side
        cy += rng.uniform(-shift, shift) * side
    return np.array([cx - 0.5 * side, cy - 0.5 * side, side])


def _affine(box: np.ndarray, size: int) -> np.ndarray:
    """(2, 3) cv2.warpAffine matrix from full-image to crop array coordinates
    (array coordinates put pixel centres at integers, hence the half-pixel terms)."""
    u0, v0, side = (float(v) for v in box)
    s = size / side
    return np.array([[s, 0.0, s * (0.5 - u0) - 0.5], [0.0, s, s * (0.5 - v0) - 0.5]])


def crop_image(image: np.ndarray, box: np.ndarray, size: int = 64, nearest: bool = False) -> np.ndarray:
    """Resample an image inside a crop box; outside the image is 0.

    Args:
        image: (H, W[, C]) image.
        box: ``(u0, v0, side)`` px (:func:`crop_box`).
        size: crop side, px.
        nearest: nearest-neighbour sampling (masks, depth) instead of bilinear (RGB and
            primitives).

    Returns:
        (size, size[, C]) crop, same dtype.
    """
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpAffine(image, _affine(box, size), (size, size), flags=flags,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def to_crop(points: np.ndarray, box: np.ndarray, size: int = 64) -> np.ndarray:
    """Map full-image points to crop pixels.

    Args:
        points: (..., 2) image points, px.
        box: ``(u0, v0, side)`` px.
        size: crop side, px.

    Returns:
        (..., 2) crop points, px.
    """
    u0, v0, side = (float(v) for v in box)
    return (np.asarray(points, np.float64) - [u0, v0]) * (size / side)


def to_image(points: np.ndarray, box: np.ndarray, size: int = 64) -> np.ndarray:
    """Map crop pixels back to full-image points.

    Args:
        points: (..., 2) crop points, px.
        box: ``(u0, v0, side)`` px.
        size: crop side, px.

    Returns:
        (..., 2) image points, px.
    """
    u0, v0, side = (float(v) for v in box)
    return np.asarray(points, np.float64) * (side / size) + [u0, v0]
