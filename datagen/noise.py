"""Depth-sensor noise for RGB-D realism (off by default; stored beside the exact depth).

Structured-light/ToF-like model: axial Gaussian noise with sigma = a + b (z / 1000 mm)^2
(Nguyen et al., 3DIMPVT 2012 report ~1.2 mm + quadratic growth for the Kinect),
dropout at depth discontinuities (a pixel whose 4-neighbourhood spans more than
``edge_threshold`` mm is dropped with probability ``edge_dropout``), and quantization.
"""

from __future__ import annotations

import numpy as np

from .config import NoiseConfig


def noisy_depth(depth: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Simulated sensor noise on a depth image.

    Args:
        depth: (H, W) float32 depth, mm (0 = no measurement).
        cfg: the noise model (``labels.noise``).
        rng: the random generator.

    Returns:
        (H, W) float32 noisy depth, mm; 0 stays 0.
    """
    z = depth.astype(np.float64)
    valid = z > 0
    sigma = cfg.sigma_a + cfg.sigma_b * (z / 1000.0) ** 2
    out = z + rng.normal(size=z.shape) * sigma
    pad = np.pad(z, 1, mode="edge")
    neigh = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:], z])
    jump = neigh.max(0) - neigh.min(0)
    drop = (jump > cfg.edge_threshold) & (rng.uniform(size=z.shape) < cfg.edge_dropout)
    out = np.round(out / cfg.quantum) * cfg.quantum
    out[~valid | drop | (out <= 0)] = 0.0
    return out.astype(np.float32)
