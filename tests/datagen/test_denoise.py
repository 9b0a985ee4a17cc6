"""Denoised path tracing (render.denoise, datagen.denoise) and the sampler choice
(render.sampler), at tiny scale: deterministic bytes, labels unchanged, closer to a
converged render than raw at the same samples, and one line for a missing or failing
denoiser."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datagen import pipeline
from datagen.config import load_config
from evaluation import bop
from tests.cli import run

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "configs" / "datagen" / "tiny.yaml"
SMALL = {"camera.width": 80, "camera.height": 60, "labels.rgb_format": "png", "images_per_scene": 1}


def _scene(**render):
    cfg = load_config(TINY, **SMALL, **{f"render.{k}": v for k, v in render.items()})
    from datagen.objects.sets import resolve

    s = resolve("builtin")
    job = pipeline.SceneJob("/nonexistent", "train_pbr", 0, 7, cfg, str(s.models_dir), (1, 5, 10),
                            flat_shading=True)
    return pipeline.setup_scene(job)


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return float(10 * np.log10(255.0**2 / mse))


@pytest.fixture(scope="module")
def images() -> dict[str, object]:
    pytest.importorskip("mitsuba_oidn")
    out = {}
    for name, kw in {"raw": {"spp": 4, "denoise": False}, "denoised": {"spp": 4, "denoise": True},
                     "ref": {"spp": 256, "max_depth": 6, "denoise": False}}.items():
        out[name] = pipeline.render_image(_scene(**kw), 0)
    out["denoised_again"] = pipeline.render_image(_scene(spp=4, denoise=True), 0)
    return out


def test_denoised_is_closer_to_the_converged_render(images):
    ref = images["ref"].rgb
    raw, den = _psnr(images["raw"].rgb, ref), _psnr(images["denoised"].rgb, ref)
    assert den > raw + 3.0, (raw, den)


def test_denoising_is_deterministic_and_leaves_the_labels(images):
    a, b, raw = images["denoised"], images["denoised_again"], images["raw"]
    assert np.array_equal(a.rgb, b.rgb)
    assert not np.array_equal(a.rgb, raw.rgb)
    assert np.array_equal(a.labels.depth, raw.labels.depth)
    for x, y in zip(a.labels.masks + a.labels.masks_visib + a.labels.primitives,
                    raw.labels.masks + raw.labels.masks_visib + raw.labels.primitives, strict=True):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("sampler", ["stratified", "multijitter", "ldsampler", "orthogonal"])
def test_samplers_render(sampler):
    im = pipeline.render_image(_scene(spp=4, sampler=sampler), 0)
    assert im.rgb.shape == (60, 80, 3) and im.rgb.std() > 1


def _fake_oidn(tmp_path: Path, body: str) -> dict[str, str]:
    d = tmp_path / "fake"
    d.mkdir()
    (d / "mitsuba_oidn.py").write_text(body)
    return {"PYTHONPATH": f"{d}:{REPO}"}


@pytest.mark.parametrize("case", ["missing", "failing"])
def test_a_missing_or_failing_denoiser(tmp_path, case):
    body = ('raise ImportError("simulated: no OIDN library")\n' if case == "missing" else
            'class Quality:\n    High = Balanced = Fast = 0\n\n\n'
            'class DeviceType:\n    CPU = 0\n\n\n'
            'class Device:\n    def __init__(self, t):\n        pass\n\n    def commit(self):\n        pass\n\n\n'
            'def denoise(*a, **k):\n    raise RuntimeError("simulated: OIDN device failed")\n')
    env = _fake_oidn(tmp_path, body)
    common = ["--objects", "builtin", "--obj-ids", "1", "--config", TINY, "--set", "camera.width=48",
              "--set", "camera.height=36", "--set", "images_per_scene=1", "--set", "labels.rgb_format=png"]
    r = run("datagen", "render", "--dataset", tmp_path / "on", *common, "--set", "render.denoise=true",
            env_extra=env, timeout=300)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "render.denoise" in r.stderr, r.stderr
    assert "simulated" in r.stderr and "Traceback" not in r.stderr
    assert not list((tmp_path / "on").glob("train_pbr/0*"))  # no half-written scene
    r = run("datagen", "render", "--dataset", tmp_path / "auto", *common, "--set", "render.denoise=auto",
            env_extra=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("datagen: warning: render.denoise: auto") == 1
    r = run("datagen", "render", "--dataset", tmp_path / "off", *common, "--set", "render.denoise=false",
            env_extra=env, timeout=300)
    assert r.returncode == 0, r.stderr
    im = bop.image_path(bop.scene_dir(tmp_path / "auto", "train_pbr", 0), "rgb", 0)
    raw = bop.image_path(bop.scene_dir(tmp_path / "off", "train_pbr", 0), "rgb", 0)
    assert im.read_bytes() == raw.read_bytes()  # auto went on raw


def test_unknown_render_option_is_one_line(tmp_path):
    r = run("datagen", "render", "--dataset", tmp_path / "x", "--config", TINY, "--set", "render.denoiser=true")
    assert r.returncode == 2 and "render.denoiser" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("datagen", "render", "--dataset", tmp_path / "x", "--config", TINY, "--set", "render.sampler=sobol")
    assert r.returncode == 2 and "render.sampler" in r.stderr


def test_fast_filter_quality_also_denoises(images):
    fast = pipeline.render_image(_scene(spp=4, denoise=True, denoise_quality="fast"), 0).rgb
    ref = images["ref"].rgb
    assert _psnr(fast, ref) > _psnr(images["raw"].rgb, ref) + 3.0
    assert not np.array_equal(fast, images["denoised"].rgb)  # another filter than "high"
