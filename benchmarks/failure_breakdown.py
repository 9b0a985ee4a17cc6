"""Where do the single views fail? Errors by resting pose and by neighbours in the crop.

    python benchmarks/failure_breakdown.py [--learning-out out/learning] [--method prima6drgb]
                                           [--renders 120]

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
deg.

With ``--renders N`` it then asks whether the same views fail in the training distribution:
per object and resting pose, the run's trained network on N clean crops that the online
source renders of that rest (``model.online``: the run's ``data.online`` camera, distances
and elevations, a procedural background per sheet, no jitter, no augmentation), posed as
``model predict`` poses (``model.predict.infer`` on the GT boxes, then Algorithm 1 at the calibrated sigma_o,
PnP, the box fit). It prints
the same error columns and the median keypoint error (image px). A rest that fails there
too is ambiguous or under-learnt; one that fails only on the scans is a rendering gap.
Nothing is written.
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
from evaluation.errors import add_or_adds, hull_points, project, rotation_error, transform  # noqa: E402
from evaluation.geometry.primitive import SIGMA_O, keypoints_3d  # noqa: E402
from evaluation.geometry.symmetry import symmetry_transforms  # noqa: E402
from model.config import ModelConfig  # noqa: E402
from model.online import Backgrounds, SheetRenderer, sheet_poses, stable_rotations  # noqa: E402
from model.predict import Detection, estimate, infer, load_pose_nets, read_run  # noqa: E402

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


def render_rows(out: Path, obj_id: int, n: int, seed: int = 0) -> list[tuple]:
    """(rest, ADD(-S) mm, rotation error deg, median keypoint error px) of n clean online
    crops per resting pose, posed by the run's network for object obj_id (see the module
    docstring)."""
    data, run = out / "builtin", out / "run"
    meta, _ = read_run(run, [obj_id])
    # one sheet per call: each sheet is drawn alone here
    oc = ModelConfig(**meta["config"]).data.online.model_copy(
        update={"backgrounds": ["textures"], "sheets_per_render": 1})
    if oc.rotation != "stable":
        raise SystemExit(f"{run / 'run.json'}: data.online.rotation is {oc.rotation!r}: the run has no resting poses")
    mdir = bop.models_dir(data)
    info = bop.read_models_info(mdir / "models_info.json")[obj_id]
    pn = load_pose_nets(run, [obj_id])[obj_id]
    mesh = bop.load_model(bop.model_path(mdir, obj_id))
    pn.hull = hull_points(np.asarray(mesh.vertices, np.float64))
    pts = np.asarray(bop.load_model(bop.model_path(bop.models_dir(data, eval_models=True), obj_id)).vertices, np.float64)
    syms = symmetry_transforms(info)[0]
    canon = syms if oc.symmetry == "canonical" and info.is_symmetric else None
    ren = SheetRenderer(bop.model_path(mdir, obj_id), pn.diameter, oc, canon)
    rng = np.random.default_rng(seed)
    bgs, res = Backgrounds(True, [], rng), []
    kp_model = keypoints_3d(pn.diameter).reshape(-1, 3)
    sigma_o = SIGMA_O if pn.sigma_o is None else pn.sigma_o  # as model predict
    try:
        rests = ren.rests[0]
        for k in range(len(rests)):
            done = 0
            while done < n:
                rot = stable_rotations(rng, 48, rests[k:k + 1], np.ones(1), oc.elevation)
                R, t = sheet_poses(rng, oc, ren.extent, rot, symmetries=canon)
                R, t = R[:n - done], t[:n - done]
                if not len(R):
                    continue
                sheet = ren.render_poses(rng, R, t)
                # the sheet on one background, then cropped and run as model predict does
                bg = bgs.patch(rng, max(oc.width, oc.height))[:oc.height, :oc.width].astype(np.float32)
                a = sheet.rgba[..., 3:] / 255.0
                rgb = np.clip(sheet.rgba[..., :3] + (1 - a) * bg, 0, 255).round().astype(np.uint8)
                dets = [Detection(obj_id, tuple(float(v) for v in b), None) for b in sheet.boxes]
                for i, pred in enumerate(infer({obj_id: pn}, rgb, dets)):
                    kp_gt = project(transform(R[i], t[i], kp_model), sheet.K).reshape(3, -1, 2)
                    kp_err = float(np.median(np.linalg.norm(pred.keypoints - kp_gt, axis=-1)))
                    est = estimate(pred, pn, sheet.K, sigma_o, image_size=(oc.width, oc.height))
                    if est is None:
                        res.append((k, np.nan, np.nan, kp_err))
                        continue
                    err = float(add_or_adds(est[0], est[1], R[i], t[i], pts, info.is_symmetric))
                    res.append((k, err, float(rotation_error(est[0][None], R[i] @ syms).min()), kp_err))
                done += len(R)
    finally:
        ren.close()
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--learning-out", type=Path, default=REPO / "out" / "learning")
    ap.add_argument("--method", default="prima6drgb")
    ap.add_argument("--renders", type=int, default=0, help="clean online crops per resting pose (0: none)")
    a = ap.parse_args()
    results = a.learning_out / "results" / f"{a.method}_builtin-test.csv"
    for need in (a.learning_out / "builtin", a.learning_out / "run" / "run.json", results):
        if not need.exists():
            raise SystemExit(f"{need}: not found (--learning-out must be a finished benchmarks/learning.py run)")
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
    if a.renders <= 0:
        return
    print(f"\nThe same network on {a.renders} clean online renders per resting pose (no jitter, no augmentation):")
    print(f"{'object':>6} {'group':<22} {'n':>4} {'ADD(-S) mm':>10} {'<0.1d':>6} {'rot deg':>7} {'>150':>5} "
          f"{'kp px':>6}")
    _, ids = read_run(a.learning_out / "run")
    for o in ids:
        r = np.array(render_rows(a.learning_out, o, a.renders), float)
        for k in np.unique(r[:, 0]).astype(int):
            m = r[:, 0] == k
            err, rot, kp = r[m, 1], r[m, 2], r[m, 3]
            print(f"{o:>6} {'rest ' + str(k):<22} {m.sum():>4} {np.nanmedian(err):>10.1f} "
                  f"{np.mean(err < 0.1 * info[o].diameter):>6.2f} {np.nanmedian(rot):>7.0f} "
                  f"{np.mean(rot > 150):>5.2f} {np.median(kp):>6.1f}")


if __name__ == "__main__":
    main()
