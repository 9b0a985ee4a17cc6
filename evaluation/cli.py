"""``evaluate``: BOP19, BOP24, COCO and the paper's metrics for a results file, result checks,
and symmetry annotation of object models.

    evaluate --metric bop --dataset DIR --split test --results FILE --out DIR [--workers N]
             [--scheduler tcp://HOST:PORT]
    evaluate --metric bop24 --dataset DIR --split test --results FILE --out DIR [--targets FILE]
             (also bop24_mssd, bop24_mspd, bop25_mm; 6D detection mAP, test_targets_bop24.json)
    evaluate --metric coco_bbox|coco_segm --dataset DIR --split test --results FILE --out DIR
             [--bbox amodal|visible]   (COCO AP of BOP22 2D detections, pycocotools)
    evaluate check --results FILE [--dataset DIR]
    evaluate symmetries MODELS_DIR [--obj-ids 1,2] [--tol MM | --scan] [--write] [--out FILE]
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from prima6d_common.cli import parse_obj_ids, run
from prima6d_common.progress import progress
from prima6d_common.tmpfiles import clean_stale

from . import bop, bop19, bop24

app = typer.Typer(help="BOP evaluation of 6D pose results.", add_completion=False, pretty_exceptions_enable=False)

_SHORT = {"bop19_average_recall": "AR", "bop19_average_recall_vsd": "AR_vsd", "bop19_average_recall_mssd": "AR_mssd",
          "bop19_average_recall_mspd": "AR_mspd", "add_s_accuracy_0.1d": "ADD(-S)<0.1d", "auc_adds": "AUC ADD-S",
          "auc_add_s": "AUC ADD(-S)", "evsd_recall": "e_VSD<0.3", "bop24_mAP": "mAP",
          "bop24_mAP_mssd": "mAP_mssd", "bop24_mAP_mspd": "mAP_mspd", "bop24_mAP_mssd_mm": "mAP_mssd_mm"}


@app.callback(invoke_without_command=True)
def main_cmd(
    ctx: typer.Context,
    metric: Annotated[str, typer.Option("--metric", help="bop, vsd, mssd, mspd, add, auc, evsd, all, "
                                        "or a comma-separated list; or the BOP24 6D-detection mAPs: bop24, "
                                        "bop24_mssd, bop24_mspd, bop25_mm; or COCO 2D AP: coco_bbox, coco_segm.")] = "bop",
    dataset: Annotated[Path | None, typer.Option("--dataset", help="BOP dataset folder.")] = None,
    split: Annotated[str, typer.Option("--split", help="Split folder, e.g. test.")] = "test",
    results: Annotated[Path | None, typer.Option("--results", help="BOP19 results (.csv or .json).")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Output folder: scores.json and error caches.")] = None,
    targets: Annotated[Path | None, typer.Option("--targets", help="Targets file (default: "
                                                 "DATASET/SPLITTYPE_targets_bop19.json, or _bop24.json for the "
                                                 "bop24 metrics; bop.targets_path).")] = None,
    workers: Annotated[int, typer.Option("--workers", help="Processes over scenes (0 = all cores).")] = 1,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Dask scheduler, tcp://HOST:PORT.")] = None,
    bbox: Annotated[str, typer.Option("--bbox", help="GT boxes of coco_bbox: amodal (default, as bop_toolkit) "
                                      "or visible.")] = "amodal",
    symmetric: Annotated[str, typer.Option("--symmetric", help="Objects scored with ADD-S in ADD(-S): bop "
                                           "(any symmetry in models_info) or posecnn (YCB-V list).")] = "bop",
) -> None:
    """Score a results file; writes OUT/scores.json and per-scene error caches (resumable)."""
    if ctx.invoked_subcommand is not None:
        return
    if dataset is None or results is None or out is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0 if (dataset, results, out) == (None, None, None) else 2)
    if metric in ("coco_bbox", "coco_segm"):
        _coco(dataset, split, results, out, targets, metric.removeprefix("coco_"), bbox)
        return
    detection = bop24.is_bop24(metric)
    try:
        metrics = bop24.parse_metrics(metric) if detection else bop19.parse_metrics(metric)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--metric") from None
    if symmetric not in ("bop", "posecnn"):
        raise typer.BadParameter("bop or posecnn", param_hint="--symmetric")
    n_workers = os.cpu_count() or 1 if workers == 0 else workers
    clean_stale(out, recursive=True)  # temporaries of a killed earlier run
    with progress(TextColumn("[bold]scenes"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  transient=False, name="scenes") as prog:
        task = prog.add_task("eval", total=None)

        def tick(done: int, total: int) -> None:
            prog.update(task, completed=done, total=total)

        if detection:
            scores = bop24.evaluate(dataset, results, split=split, metrics=metrics, targets_file=targets,
                                    workers=n_workers, scheduler=scheduler, cache_dir=out / "errors", progress=tick)
        else:
            scores = bop19.evaluate(dataset, results, split=split, metrics=metrics, targets_file=targets,
                                    workers=n_workers, scheduler=scheduler, cache_dir=out / "errors",
                                    symmetric=symmetric, progress=tick)
    path = out / ("scores_bop24.json" if detection else "scores.json")
    bop.write_json(path, scores.to_json())
    _print(scores, path)


def _coco(dataset: Path, split: str, results: Path, out: Path, targets: Path | None, iou_type: str,
          bbox: str) -> None:
    """``--metric coco_bbox | coco_segm``: COCO AP of BOP22 2D detections, OUT/scores_coco_*.json."""
    from . import coco

    if bbox not in coco.BBOX_TYPES:
        raise typer.BadParameter("amodal or visible", param_hint="--bbox")
    clean_stale(out, recursive=True)  # temporaries of a killed earlier run
    scores = coco.evaluate(dataset, results, split=split, iou_type=iou_type, bbox=bbox, targets_file=targets)
    path = coco.write_scores(out, scores)
    keys = ("AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large", "AR1", "AR10", "AR100")
    what = f"{iou_type}, {bbox} boxes" if iou_type == "bbox" else iou_type
    table = Table(title=f"COCO {what} ({scores.n_images} images, {scores.n_gt} GT, "
                        f"{scores.n_detections} detections)")
    table.add_column("obj_id", justify="right")
    for k in keys:
        table.add_column(k, justify="right")
    for obj_id, d in sorted(scores.per_object.items()):
        table.add_row(str(obj_id), *(f"{d[k]:.3f}" if k in d else "-" for k in keys))
    table.add_row("all", *(f"{scores.scores[k]:.3f}" for k in keys), style="bold")
    con = Console(width=140)
    con.print(table)
    for w in scores.warnings:
        con.print(f"[yellow]warning:[/yellow] {w}")
    con.print(f"wrote {path}")


def _print(scores: bop19.Scores, path: Path) -> None:
    con = Console(width=140)
    names = [k for k in _SHORT if k in scores.scores or any(k in d for d in scores.per_object.values())]
    table = Table(title=f"per object ({scores.n_targets} targets, {scores.n_estimates} estimates)")
    table.add_column("obj_id", justify="right")
    for n in names:
        table.add_column(_SHORT[n], justify="right")
    for obj_id, d in sorted(scores.per_object.items()):
        table.add_row(str(obj_id), *(f"{d[n]:.3f}" if n in d else "-" for n in names))
    table.add_row("all", *(f"{scores.scores[n]:.3f}" if n in scores.scores else "-" for n in names), style="bold")
    con.print(table)
    for w in scores.warnings:
        con.print(f"[yellow]warning:[/yellow] {w}")
    con.print(f"wrote {path}")


@app.command("calibration")
def calibration_cmd(
    dataset: Annotated[Path, typer.Option("--dataset", help="BOP dataset folder.")],
    results: Annotated[Path, typer.Option("--results", help="BOP19 results file of PrimA6D++.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: calibration.json and PNG plots.")],
    uncertainty: Annotated[Path | None, typer.Option("--uncertainty", help="Uncertainty sidecar (default: "
                                                     "RESULTS stem + .uncertainty.json).")] = None,
    split: Annotated[str, typer.Option("--split")] = "test",
    metric: Annotated[str, typer.Option("--metric", help="Metrics of the sigma_o sweep (VSD needs depth).")]
    = "mssd,mspd",
) -> None:
    """Uncertainty vs error: Spearman correlations, sigma_o sweep, sparsification and AUSE."""
    from . import calibration

    rep = calibration.analyze(dataset, results, uncertainty, out_dir=out, split=split,
                              metrics=bop19.parse_metrics(metric))
    con = Console(width=140)
    axes = "xyz"
    for a, c in enumerate(rep.spearman_keypoint):
        con.print(f"sigma_{axes[a]} vs keypoint error: " + (f"Spearman {c.rho:.3f} (n={c.n})" if c else "n/a"))
    c = rep.spearman_add
    con.print("||sigma_valid|| vs ADD(-S): " + (f"Spearman {c.rho:.3f} (n={c.n})" if c else "n/a"))
    best = max((p for p in rep.sweep if p.ar is not None), key=lambda p: p.ar, default=None)
    if best is not None:
        con.print(f"best sigma_o {best.sigma_o:.2f}: AR {best.ar:.3f} ({best.n_kept} estimates kept)")
    for w in rep.warnings:
        con.print(f"[yellow]warning:[/yellow] {w}")
    con.print(f"wrote {out / 'calibration.json'} and {len(rep.plots)} plots")


@app.command("check")
def check(results: Annotated[Path, typer.Option("--results", help="BOP19 results file (.csv or .json).")],
          dataset: Annotated[Path | None, typer.Option("--dataset", help="BOP dataset folder: also check "
                                                       "object ids against its models.")] = None) -> None:
    """Check a results file (format, rotations, per-image times, object ids, sidecar)."""
    ests = bop.read_results(results)
    if dataset is not None:
        infos = bop.read_models_info(bop.models_dir(dataset) / "models_info.json")
        for i, e in enumerate(ests):
            if e.obj_id not in infos:
                raise bop.FormatError(results, f"row {i + 1}.obj_id",
                                      f"unknown object id {e.obj_id} (dataset {dataset} has {sorted(infos)})")
    side = bop.uncertainty_path(results)
    msg = ""
    if side.is_file():
        bop.read_uncertainty(side, ests)
        msg = f", uncertainty sidecar {side.name} consistent"
    images = {(e.scene_id, e.im_id) for e in ests}
    typer.echo(f"{results}: {len(ests)} estimates in {len(images)} images, format OK{msg}")


@app.command("symmetries")
def symmetries_cmd(
    models_dir: Annotated[Path, typer.Argument(help="BOP models folder (obj_OBJID.ply, models_info.json).")],
    obj_ids: Annotated[list[str] | None, typer.Option("--obj-ids", metavar="IDS", help="Object ids: 10,5 or "
                                                      "repeated (default: all).")] = None,
    tol: Annotated[float, typer.Option("--tol", help="Tolerance (mm): max. surface distance of an accepted "
                                       "transform (CAD models).")] = 0.5,
    scan: Annotated[bool, typer.Option("--scan", help="Scanned (noisy) models: accept when the --scan-quantile "
                                       "of the surface distances <= max(--tol, --scan-tol x diameter).")] = False,
    scan_tol: Annotated[float, typer.Option("--scan-tol", help="Relative tolerance of --scan (fraction of the "
                                            "diameter).")] = 0.025,
    scan_quantile: Annotated[float, typer.Option("--scan-quantile", help="Distance quantile of --scan.")] = 0.9,
    out: Annotated[Path | None, typer.Option("--out", help="Also write a JSON report (symmetries, residuals, "
                                             "seconds) to this file.")] = None,
    write: Annotated[bool, typer.Option("--write", help="Update MODELS_DIR/models_info.json in place "
                                        "(atomically, every other field kept).")] = False,
) -> None:
    """Estimate the discrete and continuous symmetries of models, in models_info.json form."""
    import json
    import time

    from prima6d_common.errors import UserError

    from . import symmetries as sym
    from .bop.atomic import write_text

    ids = parse_obj_ids(obj_ids) or []
    if not tol > 0 or not scan_tol >= 0 or not 0 < scan_quantile <= 1:
        raise UserError("--tol must be > 0, --scan-tol >= 0 and --scan-quantile in (0, 1]")
    selected = sym.select_models(models_dir, ids)
    infos = bop.read_models_info(models_dir / "models_info.json")
    kwargs = {"tol_mm": tol, "scan_tol": scan_tol if scan else None, "scan_quantile": scan_quantile}
    results, vertices, report = {}, {}, {}
    for obj_id in selected:
        t0 = time.perf_counter()
        res, mesh = sym.annotate_model(models_dir, obj_id, **kwargs)
        dt = time.perf_counter() - t0
        results[obj_id], vertices[obj_id] = res, mesh.vertices
        lines = sym.describe(obj_id, res, dt)
        if obj_id in infos:
            missing, extra = sym.compare_annotation(res, infos[obj_id], mesh.vertices)
            lines.insert(1, "  models_info.json: " + ("same symmetries" if not missing and not extra else
                                                      f"differs ({missing} annotated not found, {extra} new)"))
        typer.echo("\n".join(lines))
        report[str(obj_id)] = {**res.to_json(), "seconds": dt}
    if out is not None:
        write_text(out, json.dumps({"models_dir": str(models_dir), "settings": kwargs, "objects": report},
                                   indent=1) + "\n")
        typer.echo(f"wrote {out}")
    if write:
        typer.echo(f"updated {sym.update_models_info(models_dir, results, vertices)} (objects "
                   f"{', '.join(map(str, results))})")


def main() -> None:
    """Console entry point."""
    run(app, "evaluate")
