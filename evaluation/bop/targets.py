"""``test_targets_bop19.json``: the (image, object, instance count) targets of BOP19."""

from __future__ import annotations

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
