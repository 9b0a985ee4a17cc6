"""Layout of a BOP dataset: finding datasets, splits, scenes and images.

DATASET/models[_eval|_cad]/, DATASET/camera.json, DATASET/test_targets_bop19.json,
DATASET/SPLIT[_TYPE]/SCENEID/{scene_camera,scene_gt,scene_gt_info}.json + image folders.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from .validate import FormatError

_SCENE_RE = re.compile(r"^\d{6}$")
_IMAGE_RE = re.compile(r"^(\d{6})\.(png|jpg|jpeg|tif)$")
SCENE_FILES = ("scene_camera.json", "scene_gt.json")

#: Model folders of the named BOP datasets, in order of preference
#: (T-LESS ships models_cad; eval models are always models_eval).
MODEL_DIRS = {"tless": ("models_cad", "models", "models_reconst")}
#: Where the BOP datasets are downloaded from (named in the messages of a missing dataset).
BOP_SITE = "https://bop.felk.cvut.cz/datasets/"


class DatasetNotFoundError(FileNotFoundError):
    """A named dataset or object set is not where it was looked for."""


def bop_root(explicit: str | Path | None = None) -> Path | None:
    """The BOP datasets root: ``explicit``, else ``$BOP_DATASETS``, else None."""
    if explicit:
        return Path(explicit).expanduser()
    env = os.environ.get("BOP_DATASETS")
    return Path(env).expanduser() if env else None


def locate_dataset(name: str, root: str | Path | None = None) -> Path:
    """The folder of BOP dataset ``name`` under the BOP root.

    Args:
        name: dataset name, e.g. ``lmo``.
        root: the BOP root; None for :func:`bop_root`'s default.

    Returns:
        ``ROOT/name``.

    Raises:
        DatasetNotFoundError: no root, or no such folder (a one-line message saying where
            it looked).
    """
    base = bop_root(root)
    if base is None:
        raise DatasetNotFoundError(
            f"dataset '{name}': no BOP root given; pass --bop-root DIR or set $BOP_DATASETS to the folder "
            f"that holds {name}/ (download {name} from {BOP_SITE} and unzip it there)")
    path = base / name
    if not path.is_dir():
        raise DatasetNotFoundError(
            f"dataset '{name}' not found: looked for {path}; download {name} (base and models zips) from "
            f"{BOP_SITE} and unzip it under {base}, or point --bop-root/$BOP_DATASETS elsewhere")
    return path


def models_dir(dataset_dir: str | Path, eval_models: bool = False, name: str | None = None) -> Path:
    """The models folder of a dataset.

    Args:
        dataset_dir: dataset folder, or a models folder itself (it holds
            models_info.json).
        eval_models: prefer ``models_eval`` (falling back to the plain models).
        name: dataset name for the plain folder's name (``models``, ``models_cad`` for
            T-LESS); default the folder's name.

    Returns:
        The first of the candidate folders that holds models_info.json.

    Raises:
        DatasetNotFoundError: none does.
    """
    d = Path(dataset_dir)
    if (d / "models_info.json").is_file() and not (d / "models").is_dir():
        return d
    names = MODEL_DIRS.get(name or d.name, ("models",))
    if eval_models:
        names = ("models_eval", *names)
    for n in names:
        if (d / n / "models_info.json").is_file():
            return d / n
    raise DatasetNotFoundError(f"{d}: no {' or '.join(n + '/models_info.json' for n in names)} (the models zip "
                               f"of a BOP dataset, from {BOP_SITE}, unzips to these)")


def is_scene_dir(path: Path) -> bool:
    """A 6-digit folder with scene_camera.json or scene_gt.json."""
    return bool(_SCENE_RE.match(path.name)) and path.is_dir() and any(
        (path / f).is_file() for f in SCENE_FILES)


def list_splits(dataset_dir: str | Path) -> list[str]:
    """Split folders (``test``, ``train_pbr``, ``test_primesense``, ...) holding scenes."""
    d = Path(dataset_dir)
    if not d.is_dir():
        raise DatasetNotFoundError(f"{d}: dataset folder not found")
    return sorted(p.name for p in d.iterdir()
                  if p.is_dir() and any(is_scene_dir(s) for s in p.iterdir()))


def split_dir(dataset_dir: str | Path, split: str) -> Path:
    """``DATASET/SPLIT``.

    Raises:
        DatasetNotFoundError: no such folder (the message names the splits that exist).
    """
    p = Path(dataset_dir) / split
    if not p.is_dir():
        raise DatasetNotFoundError(
            f"{p}: split '{split}' not found (splits here: {', '.join(list_splits(dataset_dir)) or 'none'})")
    return p


def list_scenes(dataset_dir: str | Path, split: str) -> list[int]:
    """Sorted scene ids of a split."""
    return sorted(int(p.name) for p in split_dir(dataset_dir, split).iterdir() if is_scene_dir(p))


def scene_dir(dataset_dir: str | Path, split: str, scene_id: int) -> Path:
    """``DATASET/SPLIT/SCENEID`` (6 digits)."""
    return Path(dataset_dir) / split / f"{scene_id:06d}"


def list_images(scene: str | Path) -> list[int]:
    """Sorted image ids of a scene: the keys of scene_camera.json, else the rgb files.

    Raises:
        FormatError: the scene has neither.
    """
    from .scene import read_scene_camera

    scene = Path(scene)
    cam = scene / "scene_camera.json"
    if cam.is_file():
        return sorted(read_scene_camera(cam))
    rgb = scene / "rgb"
    if not rgb.is_dir():
        raise FormatError(scene, None, "scene has neither scene_camera.json nor rgb/")
    return sorted(int(m[1]) for p in rgb.iterdir() if (m := _IMAGE_RE.match(p.name)))


def image_size(dataset_dir: str | Path, split: str, scene_id: int, im_id: int) -> tuple[int, int]:
    """Size of an image: from the dataset's camera.json, else from the image itself
    (rgb, gray or depth).

    Returns:
        (width, height), px.

    Raises:
        FormatError: neither exists.
    """
    from .images import image_path, read_depth, read_rgb
    from .scene import read_camera_json

    cam = Path(dataset_dir) / "camera.json"
    if cam.is_file():
        c = read_camera_json(cam)
        return c.width, c.height
    sdir = scene_dir(dataset_dir, split, scene_id)
    for kind in ("rgb", "gray", "depth"):
        p = image_path(sdir, kind, im_id)
        if p.is_file():
            im = read_depth(p) if kind == "depth" else read_rgb(p)
            return im.shape[1], im.shape[0]
    raise FormatError(cam, None, f"missing, and scene {scene_id} image {im_id} has no image giving the size")
