"""datagen as a library: ``pipeline.generate`` (the ``datagen render`` command as a function)
and the split of a scene into ``setup_scene`` and per-image ``render_image``, at tiny scale."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datagen import pipeline
from datagen.config import ConfigError, load_config
from evaluation import bop

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "configs" / "datagen" / "tiny.yaml"
SMALL = {"camera.width": 64, "camera.height": 48, "render.spp": 1, "labels.rgb_format": "png"}


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> tuple[Path, pipeline.GenerateSummary, list[tuple[int, int]]]:
    out = tmp_path_factory.mktemp("gen") / "ds"
    calls: list[tuple[int, int]] = []
    summary = pipeline.generate(out, "builtin", None, "test", 1, load_config(TINY), overrides=SMALL,
                                seed=4, progress=lambda done, total: calls.append((done, total)))
    return out, summary, calls


def test_generate_summary_progress_and_resume(generated):
    out, s, calls = generated
    assert (s.images, s.scenes, s.split_dir) == (2, 1, out / "test")
    # targets counts instances (the sum of inst_count), as evaluate does
    assert s.targets == sum(t.inst_count for t in bop.read_targets(bop.targets_path(out, "test"))) > 0
    assert calls == [(0, 2), (1, 2), (2, 2)]
    assert bop.read_camera_json(out / "camera.json").width == 64
    with pytest.raises(FileExistsError, match="--resume"):
        pipeline.generate(out, split="test", config=TINY, overrides=SMALL, seed=4)
    again = pipeline.generate(out, split="test", config=TINY, overrides=SMALL, seed=4, resume=True)
    assert (again.images, again.scenes) == (0, 0)


def test_overrides_of_a_config_object_are_validated(tmp_path):
    with pytest.raises(ConfigError, match="field 'render.spp'"):
        pipeline.generate(tmp_path / "x", config=load_config(TINY), overrides={"render.spp": 0})
    assert not (tmp_path / "x").exists()


def test_setup_scene_and_render_image_give_the_written_scene(generated, builtin_set):
    out, _, _ = generated
    cfg = load_config(TINY, **SMALL)
    job = pipeline.SceneJob(str(out), "test", 0, 4, cfg, str(builtin_set.models_dir),
                            tuple(builtin_set.obj_ids), flat_shading=True)
    scene = pipeline.setup_scene(job)
    assert scene.n_images == 2 and (scene.width, scene.height) == (64, 48)
    sdir = bop.scene_dir(out, "test", 0)
    gt = bop.read_scene_gt(sdir / "scene_gt.json")
    for im_id in (1, 0):  # RGB and labels do not depend on the order
        im = pipeline.render_image(scene, im_id)
        assert np.array_equal(im.rgb, bop.read_rgb(bop.image_path(sdir, "rgb", im_id)))
        assert [p.obj_id for p in im.poses] == [g.obj_id for g in gt[im_id]]
        for p, g in zip(im.poses, gt[im_id]):
            assert np.allclose(p.R, g.R, atol=1e-6) and np.allclose(p.t, g.t, atol=1e-3)
        depth = bop.read_depth_exr(bop.image_path(sdir, "depth_exr", im_id))
        assert np.allclose(im.labels.depth, depth, atol=1e-3)
        for k, visib in enumerate(im.labels.masks_visib):
            written = bop.read_mask(bop.image_path(sdir, "mask_visib", im_id, k))
            assert np.array_equal(visib, written)
    with pytest.raises(IndexError):
        pipeline.render_rgb(scene, 2)
    pipeline.setup_scene(job)  # the same render settings: reuses, and rebuilds, the renderer
    with pytest.raises(RuntimeError, match="set it up again"):
        pipeline.render_image(scene, 0)


def test_targets_count_as_evaluate_counts_them(generated):
    from evaluation import bop19
    from evaluation.gt_results import gt_estimates

    out, s, _ = generated
    scores = bop19.evaluate(out, gt_estimates(out, "test"), split="test", metrics=["mspd"])
    assert scores.n_targets == s.targets


def test_a_split_of_another_camera_is_refused(generated, tmp_path):
    out, _, _ = generated
    before = (out / "camera.json").read_bytes()
    for key, value, field in (("camera.width", 80, "width"), ("camera.fx", 600.0, "fx")):
        with pytest.raises(bop.FormatError, match=rf"camera.json: field '{field}'"):
            pipeline.generate(out, split="train_pbr", config=TINY, overrides={**SMALL, key: value}, seed=4)
    assert (out / "camera.json").read_bytes() == before
    assert not (out / "train_pbr").exists()  # refused before any scene


def test_instances_are_clamped_to_what_the_ids_allow(builtin_set):
    import trimesh

    from datagen.sampler import sample_scene

    mesh = trimesh.load(builtin_set.model_path(5), process=False)
    models = {5: (np.asarray(mesh.vertices), np.asarray(mesh.faces))}
    cfg = load_config(TINY, **{"objects.per_scene": (5, 5), "objects.max_instances": 2})
    for seed in range(3):
        spec = sample_scene(np.random.default_rng(seed), cfg, models, [5], 1)
        assert [inst.obj_id for inst in spec.instances] == [5, 5]  # 1 id x 2, not the 5 asked for
    cfg = load_config(TINY, **{"objects.per_scene": (3, 3), "objects.max_instances": 4})
    assert len(sample_scene(np.random.default_rng(0), cfg, models, [5], 1).instances) == 3


def test_generate_says_once_when_instances_are_clamped(tmp_path):
    s = pipeline.generate(tmp_path / "ds", "builtin", [5], "train_pbr", 1, TINY,
                          overrides={**SMALL, "objects.per_scene": (3, 4), "objects.max_instances": 1,
                                     "images_per_scene": 1})
    assert s.warnings == ("objects.per_scene asks for up to 4 instances, but 1 object id(s) x "
                          "objects.max_instances 1 allow 1: scenes get at most 1",)
    gt = bop.read_scene_gt(bop.scene_dir(tmp_path / "ds", "train_pbr", 0) / "scene_gt.json")
    assert [len(v) for v in gt.values()] == [1]
