"""The main job: the whole toolkit on the built-in objects, from rendering to the score table.

Stages (each one CLI call, run as a user runs it; its command is printed before it starts
and its own progress bar shows while it runs):

1. ``datagen render``   training images with primitives   -> ``OUT/builtin/train_pbr``
2. ``datagen scan``     robot-arm scan sequences          -> ``OUT/builtin/test``
3. ``model train``      one pose network per object       -> ``OUT/run``
   (with ``calibration.scenes`` > 0, before it ``datagen render`` of held-out images ->
   ``OUT/builtin/val_pbr``, on which ``model train`` then calibrates sigma_o)
4. ``model predict``    single view, RGB only             -> ``OUT/results/prima6drgb_builtin-test.csv``
5. ``model predict``    single view, RGB + ICP on depth   -> ``OUT/results/prima6drgbd_builtin-test.csv``
6. ``slam refine``      graph optimization of 4           -> ``OUT/results/slamrgb_builtin-test.csv``
7. ``slam refine``      graph optimization of 5           -> ``OUT/results/slamrgbd_builtin-test.csv``
8. ``evaluate``         BOP19 + ADD(-S) + AUC of 4-7      -> ``OUT/eval/NAME/scores.json``
9. ``evaluate calibration`` of the every-axis RGB views   -> ``OUT/eval/calibration``

When ``model.sigma_o`` is not infinite (calibrated or a number), stage 4 keeps the valid
axes only (Algorithm 1) and two more stages run it with every axis: ``model predict
--sigma-o inf`` -> ``OUT/results/prima6dfull_builtin-test.csv`` and its ``evaluate``;
stage 9 then reads that file (every estimate has all three sigmas).

Then the tables (``OUT/report.md``, ``OUT/report.json``, printed): the scores of 4-7, and
per object the AR of each method (with the every-axis run) and Spearman's rho of sigma
against the keypoint error per axis, i.e. the paper's three effects (sigma ranks error,
valid axes beat all axes, the graph beats single views); and a picture of a scan frame
with its labels (``OUT/plots/scan_labels.png``). ``OUT/stages.json`` records
each finished stage with its command and wall time; a second run skips those, and the
stages that write many files (render, scan, train) resume their own unfinished work. The
config used is kept in ``OUT/demo.json``; another config in the same folder is refused.
"""

from __future__ import annotations

import json
import math
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evaluation import bop
from evaluation.bop import atomic_path
from evaluation.bop.atomic import write_text
from prima6d_common.tmpfiles import clean_stale

from .config import DemoConfig, TrainData

__all__ = ["CHAINS", "COLUMNS", "DATASET", "FULL", "ROWS", "Stage", "StageError", "console_script",
           "evaluate_stage", "every_axis_method", "execute", "full_axis_run", "object_table", "plan", "predict_stage", "report",
           "result_path", "run", "sample_figure"]

DATASET = "builtin"  # the dataset folder's name, and so the DATASET of the result file names
CALIBRATION_SPLIT = "val_pbr"  # the held-out images of cfg.calibration
#: (single-view method, its refined method, ICP on depth, measurements) of the two chains
CHAINS = (("prima6drgb", "slamrgb", False, "RGB"), ("prima6drgbd", "slamrgbd", True, "RGB-D (ICP)"))
#: (result method, measurements, optimization) of the table's rows
ROWS = tuple(row for single, refined, _, meas in CHAINS
             for row in ((single, meas, "single view"), (refined, meas, "graph")))
#: the RGB single views with every axis (run when model.sigma_o is not infinite)
FULL = "prima6dfull"
#: scores.json keys of the table's columns and their headers
COLUMNS = (("bop19_average_recall_vsd", "AR_vsd"), ("bop19_average_recall_mssd", "AR_mssd"),
           ("bop19_average_recall_mspd", "AR_mspd"), ("bop19_average_recall", "AR"),
           ("add_s_accuracy_0.1d", "ADD(-S)"), ("auc_add_s", "AUC ADD(-S)"))


class StageError(RuntimeError):
    """A stage's command failed (the message names the stage and its exit status)."""


@dataclass(frozen=True)
class Stage:
    """One step of the demo: a CLI command and the files that show it is complete."""

    name: str
    title: str
    argv: tuple[str, ...]
    outputs: tuple[Path, ...]


def console_script(tool: str) -> str:
    """The console script beside this interpreter (the venv's), else the one on PATH."""
    local = Path(sys.executable).parent / tool
    return str(local) if local.exists() else (shutil.which(tool) or tool)


def result_path(out: Path, method: str) -> Path:
    """``OUT/results/METHOD_builtin-test.csv``, the BOP19 result name."""
    return out / "results" / f"{method}_{DATASET}-test.csv"


def plan(cfg: DemoConfig, out: Path) -> list[Stage]:
    """The stages of the demo, in order, for the config ``cfg`` and output folder ``out``."""
    data, run = out / DATASET, out / "run"
    ids = [a for o in cfg.objects for a in ("--obj-ids", str(o))]
    size = [*(["--width", str(cfg.width)] if cfg.width else []),
            *(["--height", str(cfg.height)] if cfg.height else []),
            *(["--spp", str(cfg.spp)] if cfg.spp else [])]
    sc, m = cfg.scans, cfg.model

    def render(split: str, tr: TrainData) -> tuple[str, ...]:
        ipc = ["--images-per-scene", str(tr.images_per_scene)] if tr.images_per_scene else []
        return (console_script("datagen"), "render", "--objects", "builtin", *ids, "--dataset", str(data),
                "--split", split, "--scenes", str(tr.scenes), *ipc, "--config", str(tr.datagen), *size,
                "--seed", str(tr.seed), "--resume")

    cal = cfg.calibration
    # the held-out images replace whatever the model config calibrates sigma_o on
    calibrate = ([] if not cal.scenes else
                 ["train.calibrate_on=dataset", f"train.calibrate_split={CALIBRATION_SPLIT}",
                  *([f"train.calibrate={cal.crops}"] if cal.crops else [])])

    stages = [
        Stage("render", "training images (datagen render)", render("train_pbr", cfg.train), (data / "train_pbr",)),
        Stage("scan", "robot scan sequences (datagen scan)",
              (console_script("datagen"), "scan", "--objects", "builtin", *ids, "--dataset", str(data), "--split", "test",
               "--scenes", str(sc.scenes), "--frames", str(sc.frames), "--config", str(sc.datagen), *size,
               "--seed", str(sc.seed), "--resume"),
              (data / "test", bop.targets_path(data, "test"))),
        Stage("train", "pose networks (model train)",
              (console_script("model"), "train", "--dataset", str(data), "--split", "train_pbr", "--run", str(run),
               "--obj-ids", ",".join(map(str, cfg.objects)), "--config", str(m.config),
               *(["--epochs", str(m.epochs)] if m.epochs else []),
               *(a for kv in [*m.set, *calibrate] for a in ("--set", kv)),
               "--segnet" if m.detections == "segnet" else "--no-segnet", "--resume"),
              (run / "run.json",)),
    ]
    if cal.scenes:
        stages.insert(2, Stage("render-calibration", "held-out images for sigma_o (datagen render)",
                               render(CALIBRATION_SPLIT, cal), (data / CALIBRATION_SPLIT,)))
    stages += [predict_stage(cfg, out, single, m.sigma_o, icp) for single, _, icp, _ in CHAINS]
    if full_axis_run(cfg):
        stages.append(predict_stage(cfg, out, FULL, math.inf))
    for single, refined, _, _ in CHAINS:
        stages.append(Stage(
            f"refine-{refined}", f"graph optimization of {single} (slam refine)",
            (console_script("slam"), "refine", "--dataset", str(data), "--split", "test", "--results",
             str(result_path(out, single)), "--out", str(result_path(out, refined)), "--config", str(cfg.slam)),
            (result_path(out, refined),)))
    stages += [evaluate_stage(cfg, out, method) for method, _, _ in ROWS]
    if full_axis_run(cfg):
        stages.append(evaluate_stage(cfg, out, FULL))
    every = every_axis_method(cfg)
    stages.append(Stage(
        "calibration", f"uncertainty vs error of {every} (evaluate calibration)",
        (console_script("evaluate"), "calibration", "--dataset", str(data), "--split", "test", "--results",
         str(result_path(out, every)), "--out", str(out / "eval" / "calibration")),
        (out / "eval" / "calibration" / "calibration.json",)))
    return stages


def full_axis_run(cfg: DemoConfig) -> bool:
    """Whether the RGB single views keep only the valid axes, so that an every-axis run
    (``FULL``) is made beside them."""
    return cfg.model.sigma_o is None or math.isfinite(cfg.model.sigma_o)


def every_axis_method(cfg: DemoConfig) -> str:
    """The method of the RGB single views with every axis: ``FULL``, or ``prima6drgb``
    itself when it already keeps every axis (sigma_o inf)."""
    return FULL if full_axis_run(cfg) else "prima6drgb"


def _write_json(path: Path, obj: object) -> None:
    """Atomic JSON in insertion order (stages.json lists the stages as they ran)."""
    write_text(path, json.dumps(obj, indent=1) + "\n")


def predict_stage(cfg: DemoConfig, out: Path, method: str, sigma_o: float | None, icp: bool = False) -> Stage:
    """``model predict`` of the scans into ``result_path(out, method)`` at ``sigma_o``
    (None: the calibrated thresholds stored with the weights)."""
    m = cfg.model
    so = "calibrated" if sigma_o is None else f"{sigma_o:g}"
    return Stage(
        f"predict-{method}", f"single view, {'RGB + ICP on depth' if icp else 'RGB'}, sigma_o {so} (model predict)",
        (console_script("model"), "predict", "--dataset", str(out / DATASET), "--split", "test", "--run", str(out / "run"),
         "--out", str(result_path(out, method)), "--detections", m.detections, "--fit", m.fit,
         *([] if sigma_o is None else ["--sigma-o", f"{sigma_o:g}"]),
         *(["--icp", "--sigma-icp", f"{m.sigma_icp:g}"] if icp else [])),
        (result_path(out, method),))


def evaluate_stage(cfg: DemoConfig, out: Path, method: str) -> Stage:
    """``evaluate`` of ``result_path(out, method)`` into ``OUT/eval/METHOD/scores.json``."""
    return Stage(
        f"evaluate-{method}", f"scores of {method} (evaluate)",
        (console_script("evaluate"), "--metric", cfg.evaluate.metrics, "--dataset", str(out / DATASET), "--split", "test",
         "--results", str(result_path(out, method)), "--out", str(out / "eval" / method),
         "--workers", str(cfg.evaluate.workers)),
        (out / "eval" / method / "scores.json",))


def execute(st: Stage) -> float:
    """Run a stage's command (its output on this terminal); returns its wall time (s).
    Raises StageError on a non-zero exit or a missing output.

    A SIGTERM to this process (``kill``, ``pkill``) ends the stage's process too (SIGTERM,
    then SIGKILL after 30 s), instead of leaving it running without its parent; Ctrl-C
    reaches both already (one process group).
    """
    t0 = time.perf_counter()
    proc = subprocess.Popen(list(st.argv))
    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if main else None

    def _terminated(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    if main:
        signal.signal(signal.SIGTERM, _terminated)
    try:
        rc = proc.wait()
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if main:
            signal.signal(signal.SIGTERM, previous)
    if rc != 0:
        raise StageError(f"stage {st.name} failed (exit {rc}): {' '.join(st.argv)}")
    missing = [str(p) for p in st.outputs if not p.exists()]
    if missing:
        raise StageError(f"stage {st.name} wrote no {', '.join(missing)}")
    return time.perf_counter() - t0


def _read_json(path: Path) -> dict:
    try:
        obj = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise StageError(f"{path}: malformed JSON ({e.msg} at line {e.lineno}); delete it to redo") from None
    if not isinstance(obj, dict):
        raise StageError(f"{path}: expected a JSON object")
    return obj


def _check_config(out: Path, cfg: DemoConfig) -> None:
    """Keep one config per output folder: a rerun with another one would mix their outputs."""
    path = out / "demo.json"
    mine = json.loads(cfg.model_dump_json())
    if path.is_file():
        old = _read_json(path)
        if old != mine:
            diff = sorted(k for k in set(old) | set(mine) if old.get(k) != mine.get(k))
            raise StageError(f"{path}: {out} was made with another config (differs in {', '.join(diff)}); "
                             "use another --out or delete the folder")
        return
    out.mkdir(parents=True, exist_ok=True)
    _write_json(path, mine)


def run(cfg: DemoConfig, out: str | Path, log: Callable[[str], None] = print,
        only: Sequence[str] | None = None) -> dict:
    """Run (or resume) every stage, then write and return the report (see :func:`report`).

    ``only``: stage names to run (their inputs must exist); None = all. While some stage is
    not done, no report is made and ``{}`` is returned.
    Raises StageError when a stage fails (the stages before it stay recorded as done).
    """
    out = Path(out)
    clean_stale(out, recursive=True)  # temporaries of a killed earlier run
    stages = plan(cfg, out)
    unknown = sorted(set(only or ()) - {st.name for st in stages})
    if unknown:
        raise StageError(f"--only: unknown stage {', '.join(unknown)} (stages: {', '.join(st.name for st in stages)})")
    _check_config(out, cfg)
    record_path = out / "stages.json"
    done: dict = _read_json(record_path) if record_path.is_file() else {}
    t_all = time.perf_counter()
    for i, st in enumerate(stages, 1):
        if only is not None and st.name not in only:
            continue
        head = f"[{i}/{len(stages)}] {st.title}"
        if st.name in done and all(p.exists() for p in st.outputs):
            log(f"{head}: done in an earlier run ({done[st.name]['seconds']:.0f} s), reused")
            continue
        log(f"{head}\n  $ {' '.join(st.argv)}")
        done[st.name] = {"command": list(st.argv), "seconds": round(execute(st), 2)}
        _write_json(record_path, done)
    left = [st.name for st in stages if st.name not in done]
    if left:  # only some stages were asked for
        log(f"demo: not done yet: {', '.join(left)}; run without --only for the table")
        return {}
    fig = out / "plots" / "scan_labels.png"
    if not fig.is_file():
        sample_figure(out / DATASET, fig)
    rep = report(cfg, out, done)
    log(rep["table"])
    log(f"demo: {time.perf_counter() - t_all:.0f} s this run, {rep['seconds']:.0f} s of stages in all; "
        f"outputs in {out}")
    return rep


def _jitter(out: Path, refined: str) -> dict:
    """The median spread of the landmarks' world poses over the frames (``slam refine``'s
    jitter summary: before = single views, after = refined, online = iSAM2 per frame)."""
    from slam.refine import sidecar_paths

    path = sidecar_paths(result_path(out, refined))[1]
    return json.loads(path.read_text())["summary"] if path.is_file() else {}


def _fmt_spread(d: dict | None) -> str:
    if not d:
        return "-"
    r = d.get("rot_deg")
    return f"{d['trans_mm']:.1f} mm / " + ("-" if r is None else f"{r:.2f}°")


def object_table(cfg: DemoConfig, out: Path) -> tuple[list[dict], str]:
    """Per object: the AR (BOP19) of every result file and Spearman's rho of sigma against
    the keypoint error per axis (the RGB estimates of ``evaluate calibration``, every axis).

    Returns:
        One dict per object ``{obj_id, ar: {method: AR or None}, rho: [x, y, z] or None,
        n}`` (n: estimates matched to the ground truth) and the Markdown table.
    """
    from evaluation.calibration import spearman

    methods = [x for m, _, _ in ROWS for x in ((m, FULL) if m == "prima6drgb" and full_axis_run(cfg) else (m,))]
    scores = {m: json.loads((out / "eval" / m / "scores.json").read_text()) for m in methods}
    cal_path = out / "eval" / "calibration" / "calibration.json"
    cal = json.loads(cal_path.read_text()) if cal_path.is_file() else {"estimates": []}
    rows = []
    for o in cfg.objects:
        recs = [r for r in cal["estimates"] if r["obj_id"] == o]
        sig = np.array([r["sigma"] for r in recs], float).reshape(-1, 3)
        err = np.array([r["keypoint_error_px"] for r in recs], float).reshape(-1, 3)
        rho = [spearman(sig[:, a], err[:, a]) for a in range(3)]
        rows.append({"obj_id": o, "n": len(recs),
                     "ar": {m: scores[m].get("per_object", {}).get(str(o), {}).get("bop19_average_recall")
                            for m in methods},
                     "rho": [None if c is None else c.rho for c in rho]})
    names = {m: meas + (" graph" if opt == "graph" else "") for m, meas, opt in ROWS} | {FULL: "RGB every axis"}
    head = ["object", *(f"AR {names[m]}" for m in methods), "rho(sigma, kp error) x/y/z (n)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([str(r["obj_id"]), *("-" if r["ar"][m] is None else f"{r['ar'][m]:.3f}"
                                                              for m in methods),
                                        "/".join("-" if v is None else f"{v:.2f}" for v in r["rho"])
                                        + f" ({r['n']})"]) + " |")
    return rows, "\n".join(lines)


def report(cfg: DemoConfig, out: str | Path, done: dict | None = None) -> dict:
    """Collect the scores of the four result files into one table.

    Rows: RGB vs RGB-D (ICP) x single view vs graph optimization; columns AR_vsd, AR_mssd,
    AR_mspd, AR (BOP19), ADD(-S) < 0.1 d, AUC of ADD(-S) (0-10 cm), the estimates scored and
    the median jitter of the object poses in the robot base frame over a scan, over the
    landmarks seen in two frames or more (single view: ``before``; graph: ``after`` and the
    online iSAM2 figure).

    Then the per-object table of :func:`object_table`.

    Writes ``OUT/report.json`` and ``OUT/report.md``; returns the JSON dict with the
    Markdown tables under ``table``.
    """
    out = Path(out)
    done = done if done is not None else _read_json(out / "stages.json")
    rows = []
    for single, refined, _, meas in CHAINS:
        jit = _jitter(out, refined)  # before = the single views, after / online = the graph's
        for method, opt in ((single, "single view"), (refined, "graph")):
            scores = json.loads((out / "eval" / method / "scores.json").read_text())
            graph = opt == "graph"
            rows.append({"method": method, "measurements": meas, "optimization": opt,
                         **{k: scores.get(k) for k, _ in COLUMNS},
                         "estimates": scores.get("estimates_count"), "targets": scores.get("targets_count"),
                         "jitter": jit.get("after" if graph else "before"),
                         "jitter_online": jit.get("online") if graph else None,
                         "jitter_landmarks": jit.get("landmarks", 0)})
    seconds = sum(v["seconds"] for v in done.values())
    n_train = sum(1 for _ in (out / DATASET / "train_pbr").glob("*/rgb/*")) if (out / DATASET).is_dir() else 0
    run_json = out / "run" / "run.json"
    train_cfg = json.loads(run_json.read_text())["config"]["train"] if run_json.is_file() else {}
    epochs = cfg.model.epochs or train_cfg.get("epochs")
    budget = train_cfg.get("max_minutes")
    epochs = f"{epochs} epochs" + (f" or {budget:g} min per object, whichever ends first" if budget else "")
    scale = (f"objects {', '.join(map(str, cfg.objects))}; {n_train} training images, {epochs} "
             f"({cfg.model.config}); {cfg.scans.scenes} scans x {cfg.scans.frames} frames; "
             f"detections {cfg.model.detections}, sigma_o "
             f"{'calibrated' if cfg.model.sigma_o is None else format(cfg.model.sigma_o, 'g')}; "
             f"stage wall time {seconds:.0f} s")
    head = ["measurements", "optimization", *(h for _, h in COLUMNS), "estimates / targets",
            "jitter t / r (landmarks)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["measurements"], r["optimization"],
                 *("-" if r[k] is None else f"{r[k]:.3f}" for k, _ in COLUMNS),
                 f"{r['estimates']}/{r['targets']}",
                 _fmt_spread(r["jitter"]) + (f", online {_fmt_spread(r['jitter_online'])}"
                                             if r["jitter_online"] else "") + f" ({r['jitter_landmarks']})"]
        lines.append("| " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    objects, obj_table = object_table(cfg, out)
    table = f"{table}\n\nPer object:\n\n{obj_table}"
    rep = {"scale": scale, "rows": rows, "objects": objects, "seconds": seconds,
           "stages": {k: v["seconds"] for k, v in done.items()}, "table": f"{scale}\n\n{table}"}
    _write_json(out / "report.json", {k: v for k, v in rep.items() if k != "table"})
    write_text(out / "report.md", f"# prima6d demo\n\n{scale}\n\n{table}\n\n"
               "![a scan frame: RGB, depth, visible masks, x/y/z primitives](plots/scan_labels.png)\n\n"
               "Uncertainty vs error of the RGB single views: eval/calibration/*.png\n")
    return rep


def sample_figure(data: Path, out_png: Path, split: str = "test", scene_id: int | None = None,
                  im_id: int | None = None) -> Path:
    """One image of ``data`` beside its labels: RGB | depth | visible masks | the x, y and z
    primitives of all instances (each drawn over the dimmed RGB). Written atomically as PNG.

    Default: the first image of the first scene of ``split``.
    """
    import numpy as np
    from PIL import Image

    scene_id = bop.list_scenes(data, split)[0] if scene_id is None else scene_id
    sdir = bop.scene_dir(data, split, scene_id)
    gts = bop.read_scene_gt(sdir / "scene_gt.json")
    im_id = min(gts) if im_id is None else im_id
    rgb = bop.read_rgb(bop.image_path(sdir, "rgb", im_id))
    depth = bop.read_depth(bop.image_path(sdir, "depth", im_id)).astype(np.float32)
    valid = depth > 0
    lo, hi = (np.percentile(depth[valid], [1, 99]) if valid.any() else (0.0, 1.0))
    dep = np.where(valid, 255 * (1 - np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)), 0).astype(np.uint8)
    masks = np.zeros_like(rgb)
    rng = np.random.default_rng(0)
    prims = [np.zeros_like(rgb) for _ in range(3)]
    for gt_id in range(len(gts[im_id])):
        m = bop.read_mask(bop.image_path(sdir, "mask_visib", im_id, gt_id))
        masks[m] = rng.integers(64, 256, 3)
        for a, axis in enumerate("xyz"):
            p = bop.read_primitive(bop.image_path(sdir, f"primitive_{axis}", im_id, gt_id))
            prims[a] = np.maximum(prims[a], p)
    dim = (rgb * 0.35).astype(np.uint8)
    over = [np.where(p.max(-1, keepdims=True) > 0, p, dim) for p in prims]
    row = np.concatenate([rgb, np.repeat(dep[..., None], 3, -1), masks, *over], axis=1)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_png) as tmp:
        Image.fromarray(row).save(tmp, format="PNG")
    return out_png
