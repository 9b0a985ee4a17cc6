"""``datagen primitives``: x/y/z rotation-axis primitive images for an existing BOP
dataset (real T-LESS or LM-O training images, say) from its scene_gt, so the model can
train on real data too. Images are written atomically; existing ones are kept unless
``overwrite``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from evaluation import bop

from .labels import Labeler


def write_primitives(dataset: str | Path, split: str, overwrite: bool = False,
                     progress: Callable[[int, int], None] | None = None) -> int:
    """Render primitive_x|y|z/IMID_GTID.png for every GT instance of a split.

    Uses the dataset's models (diameters from models_info.json) and each image's cam_K.

    Args:
        dataset: dataset folder.
        split: the split.
        overwrite: rewrite existing images.
        progress: progress(done, total), called in scenes, or None.

    Returns:
        The number of instances written.
    """
    dataset = Path(dataset)
    mdir = bop.models_dir(dataset)
    infos = bop.read_models_info(mdir / "models_info.json")
    labelers: dict[tuple[int, int], Labeler] = {}
    scenes = bop.list_scenes(dataset, split)
    n = 0
    for k, s in enumerate(scenes):
        sdir = bop.scene_dir(dataset, split, s)
        gt = bop.read_scene_gt(sdir / "scene_gt.json")
        cams = bop.read_scene_camera(sdir / "scene_camera.json")
        for im_id, poses in sorted(gt.items()):
            if im_id not in cams:
                raise bop.FormatError(sdir / "scene_camera.json", str(im_id), "image of scene_gt.json has no camera")
            size = bop.image_size(dataset, split, s, im_id)
            if size not in labelers:
                labelers[size] = Labeler(*size)
            lab = labelers[size]
            for gt_id, g in enumerate(poses):
                if g.obj_id not in infos:
                    raise bop.FormatError(sdir / "scene_gt.json", f"{im_id}[{gt_id}].obj_id",
                                          f"unknown object id {g.obj_id} (models: {sorted(infos)})")
                paths = [bop.image_path(sdir, f"primitive_{a}", im_id, gt_id) for a in "xyz"]
                if not overwrite and all(p.is_file() for p in paths):
                    continue
                # the primitive needs only the diameter: no model upload
                lab.add_primitive(g.obj_id, infos[g.obj_id].diameter)
                ims = lab.primitive_images(g.obj_id, g.R, g.t, cams[im_id].K)
                for p, im in zip(paths, ims):
                    bop.write_primitive(p, im)
                n += 1
        if progress:
            progress(k + 1, len(scenes))
    for lab in labelers.values():
        lab.close()
    return n
