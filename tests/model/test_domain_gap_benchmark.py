"""benchmarks/domain_gap.py: the median keypoint error of a network whose keypoints are
the GT ones moved by a known amount (a stand-in network, so the figure is known)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from benchmarks.domain_gap import median_errors
from evaluation.bop import ModelInfo
from model.data import keypoint_targets

DIAM = 100.0
K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])


class Given(torch.nn.Module):
    """A stand-in network: the given (n, 3, 14, 2) crop keypoints, for the crops in call order."""

    def __init__(self, kps: np.ndarray) -> None:
        super().__init__()
        self.kps, self.i = torch.as_tensor(kps, dtype=torch.float32), 0

    def forward(self, x: torch.Tensor) -> dict:
        out = self.kps[self.i:self.i + len(x)]
        self.i += len(x)
        return {"keypoints": out, "log_sigma": torch.zeros(len(x), 3)}


def test_median_error_of_shifted_keypoints_is_the_shift_in_image_px():
    """Crops of side 128 image px at 64 px: a shift of (1.5, 2) crop px is (3, 4) image
    px, 5 px for every keypoint, so 5 px per axis; the median over crops with shifts
    5, 5 and 50 px is 5."""
    info = ModelInfo(diameter=DIAM, min=np.full(3, -40.0), size=np.full(3, 80.0))
    items, kps = [], []
    for k, scale in enumerate((1.0, 1.0, 10.0)):
        R, t = np.eye(3), np.array([10.0 * k, 0.0, 600.0])
        box = np.array([100.0, 60.0, 128.0])
        kp = keypoint_targets(R, t, K, DIAM, box, 64) + scale * np.array([1.5, 2.0])
        kps.append(kp)
        items.append({"crop": torch.zeros(3, 64, 64), "box": box, "R": R, "t": t, "K": K})
    med = median_errors(Given(np.stack(kps)), items, info, 64)
    assert med == pytest.approx([5.0, 5.0, 5.0], abs=1e-4)
