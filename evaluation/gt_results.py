"""Write the ground truth of a split as a results file: the reference input of an
evaluation, whose scores are perfect by definition.

BOP19 poses (score 1, time 0), whose BOP19 recalls are 1; with ``--coco``, BOP22 2D
detections from each scene's scene_gt_coco.json (score 1, time -1, the target images
only, as bop_toolkit ``scripts/create_coco_results_file_from_gt.py``), whose COCO bbox
and segm AP are 1.

    python -m evaluation.gt_results --dataset DIR --split test --out gt_DATASET-test.csv
    python -m evaluation.gt_results --dataset DIR --split test --coco [--bbox visible] --out gt_DATASET-test.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from . import bop, coco


def gt_estimates(dataset: str | Path, split: str) -> list[bop.Estimate]:
    """One estimate per GT instance of every scene of ``split``."""
    out = []
    for s in bop.list_scenes(dataset, split):
        gt = bop.read_scene_gt(bop.scene_dir(dataset, split, s) / "scene_gt.json")
        out += [bop.Estimate(s, im, g.obj_id, 1.0, g.R, g.t, 0.0) for im, gs in sorted(gt.items()) for g in gs]
    return out


def gt_detections(dataset: str | Path, split: str, bbox: str = "amodal",
                  targets_file: str | Path | None = None) -> list[coco.Detection]:
    """One detection per COCO GT annotation of the target images (ignore regions included).

    Args:
        dataset: BOP dataset folder.
        split: split folder, e.g. "test".
        bbox: "amodal" (scene_gt_coco.json boxes) or "visible" (the boxes bbox AP with
            ``bbox="visible"`` scores against).
        targets_file: default ``DATASET/test_targets_bop19.json``; every image if absent.

    Returns:
        Detections (score 1, time -1) with the GT box (px) and segmentation.
    """
    out = []
    targets, _ = coco.target_images(dataset, split, targets_file)
    for s, ims in targets.items():
        sc = coco.load_scene_coco(dataset, split, s, "bbox", bbox)
        keep = set(sc.images if ims is None else ims)
        out += [coco.Detection(s, a["image_id"], a["category_id"], 1.0, tuple(a["bbox"]),
                               coco.as_rle(a["segmentation"], *sc.images[a["image_id"]]), -1.0)
                for a in sc.annotations if a["image_id"] in keep]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, type=Path)
    ap.add_argument("--split", default="test")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--coco", action="store_true", help="BOP22 2D detections (JSON) instead of BOP19 poses")
    ap.add_argument("--bbox", choices=coco.BBOX_TYPES, default="amodal", help="with --coco: the boxes written")
    a = ap.parse_args()
    try:
        if a.coco:
            dets = gt_detections(a.dataset, a.split, a.bbox)
            coco.write_detections(a.out, dets)
            print(f"wrote {len(dets)} GT detections to {a.out}")
            return
        ests = gt_estimates(a.dataset, a.split)
    except (bop.FormatError, bop.DatasetNotFoundError) as e:
        raise SystemExit(f"gt_results: error: {e}") from None
    bop.write_results(a.out, ests)
    print(f"wrote {len(ests)} GT estimates to {a.out}")


if __name__ == "__main__":
    main()
