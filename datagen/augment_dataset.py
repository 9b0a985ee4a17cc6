"""``datagen augment``: offline augmentation of a BOP split into a new split.

Each scene of SPLIT is copied to OUT_SPLIT with every label file hard-linked (copied
where linking fails) and its RGB images replaced by augmented ones (the union of the
visible masks tells objects from background). Photometric only, so every label stays
valid. Scenes are written to a temporary folder and renamed; complete scenes are
skipped, so an interrupted run resumes. Per-scene seeds from (seed, scene id).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from evaluation import bop

from .augment import build, load_config


def _link_tree(src: Path, dst: Path, skip: str) -> None:
    for p in src.rglob("*"):
        rel = p.relative_to(src)
        if rel.parts[0] == skip:
            continue
        q = dst / rel
        if p.is_dir():
            q.mkdir(parents=True, exist_ok=True)
            continue
        q.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(p, q)
        except OSError:
            shutil.copy2(p, q)


def augment_split(dataset: str | Path, split: str, out_split: str, config: str | Path, seed: int = 0,
                  progress: Callable[[int, int], None] | None = None,
                  overrides: dict[str, object] | None = None) -> int:
    """Augment every RGB image of ``split`` into ``out_split`` (labels linked).

    Args:
        dataset: BOP dataset folder.
        split: the source split, e.g. ``train_pbr``.
        out_split: the split to write; its complete scenes are kept (resumable).
        config: augmentation YAML (configs/augment/*.yaml).
        seed: random seed.
        progress: progress(done, total), called per scene.
        overrides: dotted config overrides, e.g. ``{"blur.p": 0.5}``.

    Returns:
        The number of images written.
    """
    dataset = Path(dataset)
    aug = build(load_config(config, **(overrides or {})))
    scenes = bop.list_scenes(dataset, split)
    n = 0
    for k, s in enumerate(scenes):
        final = bop.scene_dir(dataset, out_split, s)
        if final.is_dir():
            continue
        src = bop.scene_dir(dataset, split, s)
        tmp = final.with_name(f".{final.name}.tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        _link_tree(src, tmp, skip="rgb")
        gt = bop.read_scene_gt(src / "scene_gt.json")
        rng = np.random.default_rng([seed, s])
        for im_id in bop.list_images(src):
            path = bop.image_path(src, "rgb", im_id)
            rgb = bop.read_rgb(path)
            masks = [bop.image_path(src, "mask_visib", im_id, g) for g in range(len(gt.get(im_id, [])))]
            fg = np.zeros(rgb.shape[:2], bool)
            for m in masks:
                if m.is_file():
                    fg |= bop.read_mask(m)
            bop.write_rgb(tmp / "rgb" / path.name, aug(rgb, fg if masks else None, rng))
            n += 1
        os.replace(tmp, final)
        if progress:
            progress(k + 1, len(scenes))
    return n
