"""Procedural textures for floors and walls (no texture library can be downloaded).

All functions take a numpy Generator and return (S, S, 3) float32 linear RGB in [0, 1];
the same generator state gives the same texture.
"""

from __future__ import annotations

import cv2
import numpy as np


def value_noise(rng: np.random.Generator, size: int, octaves: int = 5, base: int = 4,
                persistence: float = 0.55) -> np.ndarray:
    """Fractal value noise: random grids of base * 2^k cells (k < octaves, at most ``size``
    cells) upsampled bicubically and summed with weights persistence^k.

    Args:
        rng: the source of randomness.
        size: side of the output, px.
        octaves: the most grids summed.
        base: cells per side of the coarsest grid.
        persistence: weight ratio of consecutive octaves.

    Returns:
        (size, size) float32, min-max normalized to [0, 1].
    """
    acc = np.zeros((size, size), np.float32)
    w_sum = 0.0
    for k in range(octaves):
        cells = base * 2 ** k
        if cells > size:
            break
        grid = rng.uniform(0, 1, (cells + 1, cells + 1)).astype(np.float32)
        up = cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)
        w = persistence ** k
        acc += w * up
        w_sum += w
    acc /= w_sum
    lo, hi = acc.min(), acc.max()
    return (acc - lo) / max(hi - lo, 1e-6)


def _palette(rng: np.random.Generator, n: int) -> np.ndarray:
    """n random colours (linear RGB), muted like real surfaces."""
    hsv = np.stack([rng.uniform(0, 180, n), rng.uniform(0, 160, n), rng.uniform(40, 230, n)], 1).astype(np.uint8)
    rgb = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0].astype(np.float32) / 255.0
    return rgb ** 2.2  # sRGB-ish to linear


def _blend(t: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> np.ndarray:
    return (1 - t)[..., None] * c0 + t[..., None] * c1


def texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A random floor/wall texture: marble-like noise, wood-like stripes, tiles,
    checker or plain noisy colour, with random palettes.

    Args:
        rng: the source of randomness.
        size: side of the texture, px.

    Returns:
        (size, size, 3) float32 linear RGB in [0, 1].
    """
    kind = rng.integers(5)
    c = _palette(rng, 3)
    n = value_noise(rng, size)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if kind == 0:  # marble: sine of a noise-warped coordinate
        t = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * rng.uniform(1, 4) + 3 * n))
        img = _blend(t, c[0], c[1])
    elif kind == 1:  # wood-like stripes
        freq = rng.uniform(4, 16)
        t = (0.5 + 0.5 * np.sin(2 * np.pi * (yy * freq + 0.6 * n))) ** 2
        img = _blend(t, c[0], c[1])
    elif kind == 2:  # tiles with grout
        k = int(rng.integers(2, 8))
        gx, gy = (xx * k) % 1, (yy * k) % 1
        grout = (np.minimum(gx, 1 - gx) < 0.04) | (np.minimum(gy, 1 - gy) < 0.04)
        img = _blend(n * 0.3, c[0], c[1])
        img[grout] = c[2] * 0.5
    elif kind == 3:  # checker
        k = int(rng.integers(2, 10))
        t = ((np.floor(xx * k) + np.floor(yy * k)) % 2).astype(np.float32)
        img = _blend(0.8 * t + 0.2 * n, c[0], c[1])
    else:  # plain with noise
        img = _blend(n, c[0], c[0] * rng.uniform(0.5, 1.0))
    grain = 1 + rng.uniform(0.02, 0.12) * (value_noise(rng, size, octaves=3, base=size // 8) - 0.5)
    return np.clip(img * grain[..., None], 0, 1).astype(np.float32)
