"""Where do the single views fail? Errors by resting pose and by neighbours in the crop.

    python benchmarks/failure_breakdown.py [--learning-out out/learning] [--method prima6drgb]

An offline study on a finished run of benchmarks/learning.py (its test scans and one result
file, ``OUT/results/METHOD_builtin-test.csv`` with its uncertainty sidecar). Each estimate is
matched to a GT instance of its object in its image as ``evaluate calibration`` matches it
(``evaluation.calibration.estimate_errors``: the smallest MSSD; ADD(-S) on the eval models).
Per object it prints, for groups of the matched estimates:

- by resting pose: the rest of ``datagen.sampler.stable_poses`` whose table normal (model
  frame) is nearest the world z seen through the instance's pose and the camera's
  ``cam_R_w2c`` (the scans place every object resting on the table);
- by neighbours: the summed area of the other instances' visible boxes inside the
  instance's crop square (side 1.2 x the longer side of its visible box, as ``model
  predict`` crops), as a fraction of the square;

the number of instances and of placements (an object resting at one place of a scan, seen
in every frame), the median ADD(-S) (mm) and its share within 0.1 d, and the median
rotation error (deg; the smallest over the model's symmetries) with the share beyond 150
deg. Nothing is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from datagen.sampler import stable_poses  # noqa: E402
from evaluation import bop  # noqa: E402
from evaluation.calibration import estimate_errors  # noqa: E402
from evaluation.errors import rotation_error  # noqa: E402
from evaluation.geometry.symmetry import symmetry_transforms  # noqa: E402

SHARES = ((0.0, 0.0), (0.0, 0.1), (0.1, np.inf))  # neighbour share groups: [lo, hi), (0, 0] = none


def neighbour_share(box: tuple, others: list[tuple]) -> float:
    """Summed area of the boxes ``others`` (x, y, w, h px) inside the crop square of ``box``,
    over the square's area."""
    x, y, w, h = box
    s = 1.2 * max(w, h)
    x0, y0 = x + w / 2 - s / 2, y + h / 2 - s / 2
    area = 0.0
    for bx, by, bw, bh in others:
        area += max(0.0, min(x0 + s, bx + bw) - max(x0, bx)) * max(0.0, min(y0 + s, by + bh) - max(y0, by))
    return area / (s * s)


def rows(out: Path, method: str) -> dict[int, list[tuple]]:
    """Per object: (placement, rest, neighbour share, ADD(-S) mm, rotation error deg) per
    matched estimate."""
    data = out / "builtin"
    mdir = bop.models_dir(data)
    info = bop.read_models_info(mdir / "models_info.json")
    path = out / "results" / f"{method}_builtin-test.csv"
    ests = bop.read_results(path)
    uncs = bop.read_uncertainty(path.with_suffix(".uncertainty.json"), ests)
    recs, _ = estimate_errors(data, ests, uncs, split="test")
    models, scenes, res = {}, {}, {}
    for r in recs:
        e = ests[r.row]
        if e.scene_id not in scenes:
            sd = bop.scene_dir(data, "test", e.scene_id)
            scenes[e.scene_id] = (bop.read_scene_gt(sd / "scene_gt.json"), bop.read_scene_gt_info(sd / "scene_gt_info.json"),
                                  bop.read_scene_camera(sd / "scene_camera.json"))
        gt, gi, cams = scenes[e.scene_id]
        if e.obj_id not in models:
            m = bop.load_model(bop.model_path(mdir, e.obj_id))
            T, _ = stable_poses(np.asarray(m.vertices, np.float64), np.asarray(m.faces))
            models[e.obj_id] = (np.array([Tk[:3, :3].T @ [0.0, 0.0, 1.0] for Tk in T]),
                                symmetry_transforms(info[e.obj_id])[0])
        normals, syms = models[e.obj_id]
        g = gt[e.im_id][r.gt_id]
        up = (cams[e.im_id].R_w2c.T @ g.R).T @ [0.0, 0.0, 1.0]  # world z in the model frame
        others = [b.bbox_visib for k, b in enumerate(gi[e.im_id]) if k != r.gt_id and b.px_count_visib > 0]
        res.setdefault(e.obj_id, []).append((
            (e.scene_id, r.gt_id), int(np.argmax(normals @ up)), neighbour_share(gi[e.im_id][r.gt_id].bbox_visib, others),
            r.add_error_mm, float(rotation_error(e.R[None], g.R @ syms).min())))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--learning-out", type=Path, default=REPO / "out" / "learning")
    ap.add_argument("--method", default="prima6drgb")
    a = ap.parse_args()
    info = bop.read_models_info(bop.models_dir(a.learning_out / "builtin") / "models_info.json")
    print(f"{'object':>6} {'group':<22} {'n':>4} {'placed':>6} {'ADD(-S) mm':>10} {'<0.1d':>6} "
          f"{'rot deg':>7} {'>150':>5}")
    for o, r in sorted(rows(a.learning_out, a.method).items()):
        place = [x[0] for x in r]
        rest, share, err, rot = (np.array([x[k] for x in r], float) for k in (1, 2, 3, 4))
        groups = [(f"rest {k}", rest == k) for k in np.unique(rest).astype(int)]
        groups += [("no neighbour" if hi == 0 else f"neighbours {lo:.1f}-{hi:.1f}",
                    share == 0 if hi == 0 else (share > lo) & (share <= hi)) for lo, hi in SHARES]
        for name, m in groups:
            if not m.any():
                continue
            n_place = len({place[i] for i in np.flatnonzero(m)})
            print(f"{o:>6} {name:<22} {m.sum():>4} {n_place:>6} {np.nanmedian(err[m]):>10.1f} "
                  f"{np.mean(err[m] < 0.1 * info[o].diameter):>6.2f} {np.nanmedian(rot[m]):>7.0f} "
                  f"{np.mean(rot[m] > 150):>5.2f}")


if __name__ == "__main__":
    main()
