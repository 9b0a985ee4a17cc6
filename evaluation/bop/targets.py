"""Targets files: ``test_targets_bop19.json`` (BOP19: image, object, instance count) and
``test_targets_bop24.json`` (BOP24 6D detection: images only)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from .atomic import write_json
from .validate import FormatError, as_int, load_json, require


def targets_path(dataset: str | Path, split: str = "test", protocol: str = "bop19") -> Path:
    """The targets file of a split, by BOP's rule: ``DATASET/{SPLIT_TYPE}_targets_{PROTOCOL}.json``
    where SPLIT_TYPE is the split name up to its first underscore (``test_primesense`` of
    T-LESS -> ``test_targets_bop19.json``)."""
    return Path(dataset) / f"{split.split('_')[0]}_targets_{protocol}.json"


@dataclass(frozen=True)
class Target:
    """Estimate the poses of ``inst_count`` instances of ``obj_id`` in one image."""

    scene_id: int
    im_id: int
    obj_id: int
    inst_count: int


def read_targets(path: str | Path) -> list[Target]:
    """Read a BOP19 targets file (a list of {scene_id, im_id, obj_id, inst_count})."""
    path = Path(path)
    data = load_json(path)
    if not isinstance(data, list):
        raise FormatError(path, None, "expected a JSON list of targets")
    out = []
    seen = set()
    for i, e in enumerate(data):
        f = f"[{i}]"
        t = Target(*(as_int(require(e, k, path, f), path, f"{f}.{k}", minimum=m)
                     for k, m in (("scene_id", 0), ("im_id", 0), ("obj_id", 1), ("inst_count", 1))))
        key = (t.scene_id, t.im_id, t.obj_id)
        if key in seen:
            raise FormatError(path, f, f"duplicate target scene {t.scene_id} image {t.im_id} object {t.obj_id}")
        seen.add(key)
        out.append(t)
    return out


def write_targets(path: str | Path, targets: list[Target]) -> None:
    """Write targets in the BOP19 format (atomically), sorted by scene, image, object."""
    rows = sorted(targets, key=lambda t: (t.scene_id, t.im_id, t.obj_id))
    write_json(path, [{"im_id": t.im_id, "inst_count": t.inst_count, "obj_id": t.obj_id,
                       "scene_id": t.scene_id} for t in rows])


@dataclass(frozen=True)
class ImageTarget:
    """A test image of the BOP24 6D-detection task: detect every object in it."""

    scene_id: int
    im_id: int


def read_targets_bop24(path: str | Path, obj_ids: Iterable[int] | None = None) -> list[ImageTarget]:
    """Read a BOP24 targets file: a list of ``{scene_id, im_id}`` (bop_toolkit
    ``scripts/create_test_targets.py``, eval_mode detection).

    As bop_toolkit's detection mode (``eval_calc_errors.py``: ``targets_org[scene][im] =
    target``), extra keys are allowed and ignored and an image listed more than once
    counts once, so a BOP19 targets file is read as its set of images. An ``obj_id``
    present must be an integer and, with ``obj_ids``, one of them (FormatError otherwise).

    Args:
        path: the JSON file.
        obj_ids: the dataset's object ids, to check ``obj_id`` keys against; None skips it.

    Returns:
        The images in order of first appearance (the toolkit's iteration order).
    """
    path = Path(path)
    data = load_json(path)
    if not isinstance(data, list):
        raise FormatError(path, None, "expected a JSON list of targets ({scene_id, im_id} per image)")
    known = None if obj_ids is None else set(obj_ids)
    out: dict[tuple[int, int], ImageTarget] = {}
    for i, e in enumerate(data):
        f = f"[{i}]"
        t = ImageTarget(*(as_int(require(e, k, path, f), path, f"{f}.{k}", minimum=0) for k in ("scene_id", "im_id")))
        if "obj_id" in e:
            o = as_int(e["obj_id"], path, f"{f}.obj_id", minimum=1)
            if known is not None and o not in known:
                raise FormatError(path, f"{f}.obj_id", f"unknown object id {o} (models: {sorted(known)})")
        if "inst_count" in e:
            as_int(e["inst_count"], path, f"{f}.inst_count", minimum=0)
        out.setdefault((t.scene_id, t.im_id), t)
    return list(out.values())


def write_targets_bop24(path: str | Path, images: Iterable[tuple[int, int]]) -> None:
    """Write a BOP24 targets file (atomically): one ``{im_id, scene_id}`` per image,
    sorted by scene and image, duplicates dropped.

    Args:
        path: the JSON file, e.g. ``targets_path(dataset, split, protocol="bop24")``.
        images: (scene_id, im_id) pairs (or ImageTargets).
    """
    rows = sorted({(int(s), int(i)) for s, i in ((t.scene_id, t.im_id) if isinstance(t, ImageTarget) else t
                                                 for t in images)})
    write_json(path, [{"im_id": i, "scene_id": s} for s, i in rows])
