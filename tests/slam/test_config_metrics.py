"""slam.config (YAML + pydantic, one-line errors) and slam.metrics (errors, jitter)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from slam import simulate as S
from slam.config import ConfigError, SlamConfig, load_config
from slam.forms import object_form
from slam.metrics import pose_errors, spread

REPO = Path(__file__).resolve().parents[2]
INFOS = S.synthetic_infos()


def test_default_yaml_is_the_default_config():
    assert load_config(REPO / "configs" / "slam" / "default.yaml") == SlamConfig()


def test_overrides_and_errors_name_the_field(tmp_path):
    assert load_config(None, **{"solver.mode": "batch", "robust.kernel": None}).solver.mode == "batch"
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects: {rot_sigma_deg: -1}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: field 'objects.rot_sigma_deg'"):
        load_config(bad)
    bad.write_text("objects: {range_ratio: 0.5}\n")  # below 1 the depth would be trusted more than the image
    with pytest.raises(ConfigError, match=r"bad.yaml: field 'objects.range_ratio'"):
        load_config(bad)
    bad.write_text("solver: {mode: fast}\n")
    with pytest.raises(ConfigError, match=r"field 'solver.mode'"):
        load_config(bad)
    bad.write_text("robust: {kernel: huber, c: 2}\n")
    with pytest.raises(ConfigError, match=r"field 'robust.c'"):
        load_config(bad)
    bad.write_text("solver: [1, 2\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")


def _rz(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def _rx(deg: float) -> np.ndarray:
    return Rotation.from_euler("x", deg, degrees=True).as_matrix()


def test_spread_of_known_perturbations():
    pose, axis = object_form(INFOS[5]), object_form(INFOS[1])
    t = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, -3.0]])
    # +-3 mm about the mean: RMS 3 mm; +-2 deg about x: RMS 2 deg
    dt, dr = spread(pose, np.stack([_rx(2), _rx(-2)]), t)
    assert dt == pytest.approx(3.0) and dr == pytest.approx(2.0)
    # rotations about the symmetry axis z do not count for the axis form, tilts do
    _, dr = spread(axis, np.stack([_rz(0), _rz(120), _rz(240)]), np.zeros((3, 3)))
    assert dr == pytest.approx(0.0, abs=1e-6)
    _, dr = spread(axis, np.stack([_rx(4) @ _rz(10), _rx(-4) @ _rz(200)]), np.zeros((2, 3)))
    assert dr == pytest.approx(4.0, abs=1e-6)


def test_symmetry_aware_errors():
    snap = object_form(INFOS[4])  # D2: a half turn about any axis is no error
    te, re = pose_errors(snap, _rx(180) @ _rz(0), np.zeros(3), np.eye(3), np.zeros(3))
    assert te == pytest.approx(0.0) and re == pytest.approx(0.0, abs=1e-6)
    flip = object_form(INFOS[2])  # continuous z with a flip: an upside-down axis is no error
    assert pose_errors(flip, _rx(180), np.zeros(3), np.eye(3), np.zeros(3))[1] == pytest.approx(0.0, abs=1e-6)
    assert pose_errors(object_form(INFOS[1]), _rx(180), np.zeros(3), np.eye(3), np.zeros(3))[1] == \
        pytest.approx(180.0)
    assert pose_errors(object_form(INFOS[5]), _rz(7), np.array([3.0, 4.0, 0.0]), np.eye(3), np.zeros(3)) == \
        pytest.approx((5.0, 7.0))
