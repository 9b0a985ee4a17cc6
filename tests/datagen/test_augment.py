"""The photometric augmentation pipeline: config validation, determinism, mask-aware ops."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datagen.augment import AugmentConfig, build, load_config

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "configs" / "augment").glob("*.yaml"))
ALL_ON = {  # every op at p = 1 (the background from generated noise)
    "background": {"p": 1, "sources": ["noise"]}, "patches": {"p": 1}, "dropout": {"p": 1},
    "colour": {"p": 1}, "brightness": {"p": 1}, "multiply": {"p": 1}, "contrast": {"p": 1},
    "gamma": {"p": 1}, "blur": {"p": 1}, "motion_blur": {"p": 1}, "gauss_noise": {"p": 1},
    "iso_noise": {"p": 1}, "jpeg": {"p": 1},
}


@pytest.fixture
def sample() -> tuple[np.ndarray, np.ndarray]:
    """A 64x64 textured image in [40, 200] and a square object mask."""
    image = np.random.default_rng(123).integers(40, 201, (64, 64, 3), dtype=np.uint8)
    mask = np.zeros((64, 64), bool)
    mask[16:44, 20:48] = True
    return image, mask


def test_identity_config_returns_input(sample):
    image, mask = sample
    aug = build(AugmentConfig())
    assert aug.ops == []
    out = aug(image, mask, np.random.default_rng(0))
    assert out.dtype == np.uint8 and np.array_equal(out, image) and out is not image


def test_same_seed_same_output_different_seed_differs(sample):
    image, mask = sample
    aug = build(AugmentConfig.model_validate(ALL_ON))
    a = aug(image, mask, np.random.default_rng(7))
    b = aug(image, mask, np.random.default_rng(7))
    c = aug(image, mask, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == image.shape and a.dtype == np.uint8


def test_background_colour_changes_exactly_the_outside(sample):
    image, mask = sample
    aug = build(AugmentConfig(background={"p": 1, "sources": ["colour"], "colour": [255, 0, 255]}))
    out = aug(image, mask, np.random.default_rng(0))
    changed = (out != image).any(-1)
    assert np.array_equal(changed, ~mask)
    assert (out[~mask] == [255, 0, 255]).all()
    assert aug(image, None, np.random.default_rng(0)).tolist() == image.tolist()  # no mask: skipped


def test_background_given_image_and_image_list(sample, tmp_path):
    import cv2

    image, mask = sample
    given = np.full_like(image, 7)
    out = build(AugmentConfig(background={"p": 1}))(image, mask, np.random.default_rng(0), given)
    assert (out[~mask] == 7).all() and np.array_equal(out[mask], image[mask])
    cv2.imwrite(str(tmp_path / "bg.png"), np.full((20, 30, 3), (0, 0, 250), np.uint8))  # BGR red
    aug = build(AugmentConfig(background={"p": 1, "sources": ["images"], "images": [tmp_path]}))
    out = aug(image, mask, np.random.default_rng(0))
    assert (out[~mask] == [250, 0, 0]).all() and np.array_equal(out[mask], image[mask])
    with pytest.raises(ValueError, match="images"):
        build(AugmentConfig(background={"p": 1, "sources": ["images"]}))


@pytest.mark.parametrize("fill", ["colour", "noise", "black"])
def test_patches_change_pixels_keep_dtype_shape(sample, fill):
    image, mask = sample
    aug = build(AugmentConfig(patches={"p": 1, "count": [2, 3], "size": [0.2, 0.4], "fill": fill}))
    out = aug(image, mask, np.random.default_rng(1))
    assert out.shape == image.shape and out.dtype == np.uint8
    changed = (out != image).any(-1)
    assert changed.any() and changed[mask].any()  # placed on the object box


def test_dropout_blacks_out_cells(sample):
    image, mask = sample
    out = build(AugmentConfig(dropout={"p": 1, "fraction": [0.5, 0.5]}))(
        image, mask, np.random.default_rng(2))
    dropped = (out == 0).all(-1)
    assert 0 < dropped.mean() < 1 and np.array_equal(out[~dropped], image[~dropped])


def test_positive_brightness_raises_mean(sample):
    image, mask = sample
    out = build(AugmentConfig(brightness={"p": 1, "add": [20, 20]}))(
        image, mask, np.random.default_rng(0))
    assert out.mean() > image.mean() + 15
    assert (out.astype(int) >= image).all()


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "x.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, field, words", [
    ("blur:\n  p: 1.5\n", "blur.p", "less than or equal to 1"),
    ("blur:\n  p: 0.5\n  sigmaa: [0, 1]\n", "blur.sigmaa", "Extra inputs"),
    ("bluur:\n  p: 0.5\n", "bluur", "Extra inputs"),
    ("brightness: {p: 1, add: [10, -10]}\n", "brightness.add", "above high"),
    ("motion_blur: {p: 1, kernel: [3, 4]}\n", "motion_blur.kernel", "odd"),
])
def test_invalid_config_names_file_and_field(tmp_path, text, field, words):
    path = _write(tmp_path, text)
    with pytest.raises(ValueError) as e:
        load_config(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{path}: ")
    assert f"field '{field}'" in msg and words in msg


@pytest.mark.parametrize("text, words", [
    ("blur: {p: 0.5\n", "malformed YAML at line"),
    ("blur: {p: 0.1}\nblur: {p: 0.2}\n", "duplicate key 'blur'"),
    ("- blur\n", "expected a mapping at the top level, got list"),
])
def test_malformed_yaml_is_one_line(tmp_path, text, words):
    path = _write(tmp_path, text)
    with pytest.raises(ValueError) as e:
        load_config(path)
    assert "\n" not in str(e.value) and str(e.value).startswith(f"{path}: ") and words in str(e.value)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_configs_load_and_run(sample, path):
    image, mask = sample
    aug = build(load_config(path))
    assert aug.ops
    rng = np.random.default_rng(0)
    outs = [aug(image, m, rng) for m in (mask, None) for _ in range(5)]
    assert all(o.shape == image.shape and o.dtype == np.uint8 for o in outs)
    assert any(not np.array_equal(o, image) for o in outs)


def test_shipped_configs_exist():
    assert {p.name for p in SHIPPED} >= {"default.yaml", "paper.yaml"}
