"""Object sets by name: ``builtin | lmo | tless | ycbv | <other BOP name> | PATH``.

``builtin`` is the 13 procedural parts shipped as data in ``datagen/objects/builtin/``
(``models/``, ``models_eval/``; regenerated only by the developer tool
``python -m datagen.objects.build``); named BOP sets are looked up
under ``--bop-root`` or ``$BOP_DATASETS``; a PATH is a BOP dataset folder (with
``models/``) or a models folder (with ``models_info.json``).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from evaluation import bop
from evaluation.bop.dataset import DatasetNotFoundError
from prima6d_common.tmpfiles import clean_stale, tmp_name

from . import parts as parts_module

#: BOP dataset names accepted as object sets (looked up under the BOP root).
BOP_SETS = ("lm", "lmo", "tless", "ycbv", "hb", "icbin", "itodd", "tudl", "tyol", "ruapc", "hope",
            "hopev2", "hot3d", "handal", "ipd", "xyzibd", "itoddmv")


@dataclass(frozen=True)
class ObjectSet:
    """Models of an object set. models_eval_dir is None when the set has none."""

    name: str
    models_dir: Path
    models_eval_dir: Path | None
    infos: dict[int, bop.ModelInfo]
    names: dict[int, str]

    @property
    def obj_ids(self) -> list[int]:
        """The object ids, sorted."""
        return sorted(self.infos)

    def model_path(self, obj_id: int, eval_models: bool = False) -> Path:
        """The PLY of an object.

        Args:
            obj_id: object id.
            eval_models: the ``models_eval`` PLY when the set has one (else ``models``).

        Returns:
            The PLY path.

        Raises:
            KeyError: ``obj_id`` is not in the set.
        """
        if obj_id not in self.infos:
            raise KeyError(f"object set '{self.name}': unknown object id {obj_id} "
                           f"(ids: {', '.join(map(str, self.obj_ids))})")
        d = self.models_eval_dir if eval_models and self.models_eval_dir else self.models_dir
        return bop.model_path(d, obj_id)

    def select(self, obj_ids: list[int] | None) -> list[int]:
        """Validate a user's ``--obj-ids``.

        Args:
            obj_ids: object ids; None or empty for all.

        Returns:
            The ids (all of the set's, sorted, for None or empty).

        Raises:
            KeyError: an id is not in the set.
        """
        if not obj_ids:
            return self.obj_ids
        unknown = [i for i in obj_ids if i not in self.infos]
        if unknown:
            raise KeyError(f"object set '{self.name}': unknown object id(s) {unknown} "
                           f"(ids: {', '.join(map(str, self.obj_ids))})")
        return list(obj_ids)


def resolve(spec: str, bop_root: str | Path | None = None) -> ObjectSet:
    """Resolve an object-set name or path (see the module docstring).

    Args:
        spec: ``builtin``, a name of :data:`BOP_SETS`, or a path.
        bop_root: the BOP root for named sets; None for ``$BOP_DATASETS``.

    Returns:
        The object set.

    Raises:
        DatasetNotFoundError: one line, when the set cannot be found or its models are
            incomplete.
    """
    if spec == "builtin":
        root = builtin_root()
        if not (root / "models_eval" / "models_info.json").is_file():
            raise DatasetNotFoundError(f"the built-in set is missing at {root} (a broken install: reinstall "
                                       f"the package, or regenerate it with python -m datagen.objects.build)")
        names = {p.obj_id: p.name for p in parts_module.builtin_parts_meta()}
        return _from_dirs("builtin", root / "models", root / "models_eval", names)
    if spec in BOP_SETS:
        ds = bop.locate_dataset(spec, bop_root)
        return _from_dataset(spec, ds)
    path = Path(spec).expanduser()
    if not path.exists():
        raise DatasetNotFoundError(
            f"object set '{spec}': not 'builtin', not a BOP dataset name ({', '.join(BOP_SETS[:4])}, ...) "
            f"and no such path")
    return _from_dataset(path.name, path)


def _from_dataset(name: str, path: Path) -> ObjectSet:
    models = bop.models_dir(path, eval_models=False, name=name)
    try:
        ev = bop.models_dir(path, eval_models=True, name=name)
    except DatasetNotFoundError:
        ev = None
    if ev == models:
        ev = None
    return _from_dirs(name, models, ev, {})


def _from_dirs(name: str, models: Path, models_eval: Path | None, names: dict[int, str]) -> ObjectSet:
    infos = bop.read_models_info(models / "models_info.json")
    missing = [i for i in infos if not bop.model_path(models, i).is_file()]
    if missing:
        raise DatasetNotFoundError(f"{models}: models_info.json lists object(s) {missing} without "
                                   f"obj_XXXXXX.ply files")
    full = {i: names.get(i, f"obj_{i:06d}") for i in infos}
    return ObjectSet(name=name, models_dir=models, models_eval_dir=models_eval, infos=infos, names=full)


# --- the built-in set ---------------------------------------------------------------------

def builtin_root() -> Path:
    """The folder of the shipped built-in set (``models/``, ``models_eval/``)."""
    return Path(__file__).resolve().with_name("builtin")


def export(obj_set: ObjectSet, out: str | Path) -> Path:
    """Copy an object set's ``models/`` (and ``models_eval/``) to ``out``, atomically per folder.

    Args:
        obj_set: the set.
        out: the output folder (created if needed); existing ``models/`` and
            ``models_eval/`` folders are replaced.

    Returns:
        ``out``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clean_stale(out)
    for src, sub in ((obj_set.models_dir, "models"), (obj_set.models_eval_dir, "models_eval")):
        if src is None:
            continue
        tmp = out / tmp_name(sub)
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            shutil.copytree(src, tmp)
            if (out / sub).exists():
                shutil.rmtree(out / sub)
            os.replace(tmp, out / sub)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out
