"""render.env_sampling_weight: the environment's share of next-event samples changes the
noise, never the expected image (Mitsuba's MIS stays unbiased for any weight)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen import pipeline
from datagen.config import load_config
from datagen.objects.sets import resolve

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "configs" / "datagen" / "tiny.yaml"


def _renders(weight: float | None, seeds: range, spp: int = 16) -> np.ndarray:
    """(n, H, W, 3) raw linear renders of one closed-room scene, one per seed."""
    cfg = load_config(TINY, **{"camera.width": 48, "camera.height": 36, "images_per_scene": 1,
                               "render.spp": spp, "render.denoise": False, "render.sampler": "independent",
                               "render.env_sampling_weight": weight, "lights.env_radiance": (0.8, 0.8)})
    scene = pipeline.setup_scene(pipeline.SceneJob("/nonexistent", "train_pbr", 0, 3, cfg,
                                                   str(resolve("builtin").models_dir), (1, 5), flat_shading=True))
    R, t = scene.spec.cameras[0]
    return np.stack([scene.renderer.render_raw(R, t, k) for k in seeds])


def test_the_weight_changes_noise_not_the_expected_image():
    n = 24
    nee, bsdf_only = _renders(1.0, range(n)), _renders(0.0, range(1000, 1000 + n))
    # the same expectation per pixel: the mean difference of the two estimators over the
    # image is within 4 standard errors of zero (independent seeds, per-pixel variances)
    d = nee.mean(0) - bsdf_only.mean(0)
    se = np.sqrt(nee.var(0, ddof=1) / n + bsdf_only.var(0, ddof=1) / n)
    z = d.sum() / np.sqrt((se**2).sum())
    assert abs(z) < 4.0, z
    # and in a closed room the environment's uniform-sphere samples mostly hit a wall, so
    # leaving it to BSDF sampling lowers the variance
    assert bsdf_only.var(0, ddof=1).mean() < nee.var(0, ddof=1).mean()


def test_the_default_is_zero_in_a_closed_room_and_one_in_the_open():
    assert load_config(TINY).render.env_sampling_weight is None
    for walls, expected in ((True, 0.0), (False, 1.0)):
        cfg = load_config(TINY, **{"camera.width": 16, "camera.height": 16, "room.walls": walls})
        scene = pipeline.setup_scene(pipeline.SceneJob("/nonexistent", "train_pbr", 0, 3, cfg,
                                                       str(resolve("builtin").models_dir), (1,), flat_shading=True))
        env = [e for e in scene.renderer._scene.emitters() if e.is_environment()]
        assert len(env) == 1 and env[0].sampling_weight() == expected
