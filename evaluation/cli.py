"""``evaluate``: BOP19 and the paper's metrics for a results file, and result checks.

    evaluate --metric bop --dataset DIR --split test --results FILE --out DIR [--workers N]
             [--scheduler tcp://HOST:PORT]
    evaluate check --results FILE [--dataset DIR]
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from prima6d_common.cli import run
from prima6d_common.progress import progress
from prima6d_common.tmpfiles import clean_stale

from . import bop, bop19

app = typer.Typer(help="BOP evaluation of 6D pose results.", add_completion=False, pretty_exceptions_enable=False)

_SHORT = {"bop19_average_recall": "AR", "bop19_average_recall_vsd": "AR_vsd", "bop19_average_recall_mssd": "AR_mssd",
          "bop19_average_recall_mspd": "AR_mspd", "add_s_accuracy_0.1d": "ADD(-S)<0.1d", "auc_adds": "AUC ADD-S",
          "auc_add_s": "AUC ADD(-S)", "evsd_recall": "e_VSD<0.3"}


@app.callback(invoke_without_command=True)
def main_cmd(
    ctx: typer.Context,
    metric: Annotated[str, typer.Option("--metric", help="bop, vsd, mssd, mspd, add, auc, evsd, all, "
                                        "or a comma-separated list.")] = "bop",
    dataset: Annotated[Path | None, typer.Option("--dataset", help="BOP dataset folder.")] = None,
    split: Annotated[str, typer.Option("--split", help="Split folder, e.g. test.")] = "test",
    results: Annotated[Path | None, typer.Option("--results", help="BOP19 results (.csv or .json).")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Output folder: scores.json and error caches.")] = None,
    targets: Annotated[Path | None, typer.Option("--targets", help="Targets file (default: "
                                                 "DATASET/SPLITTYPE_targets_bop19.json, bop.targets_path).")] = None,
    workers: Annotated[int, typer.Option("--workers", help="Processes over scenes (0 = all cores).")] = 1,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Dask scheduler, tcp://HOST:PORT.")] = None,
    symmetric: Annotated[str, typer.Option("--symmetric", help="Objects scored with ADD-S in ADD(-S): bop "
                                           "(any symmetry in models_info) or posecnn (YCB-V list).")] = "bop",
) -> None:
    """Score a results file; writes OUT/scores.json and per-scene error caches (resumable)."""
    if ctx.invoked_subcommand is not None:
        return
    if dataset is None or results is None or out is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0 if (dataset, results, out) == (None, None, None) else 2)
    try:
        metrics = bop19.parse_metrics(metric)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--metric") from None
    if symmetric not in ("bop", "posecnn"):
        raise typer.BadParameter("bop or posecnn", param_hint="--symmetric")
    n_workers = os.cpu_count() or 1 if workers == 0 else workers
    clean_stale(out, recursive=True)  # temporaries of a killed earlier run
    with progress(TextColumn("[bold]scenes"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  transient=False, name="scenes") as prog:
        task = prog.add_task("eval", total=None)
        scores = bop19.evaluate(dataset, results, split=split, metrics=metrics, targets_file=targets,
                                workers=n_workers, scheduler=scheduler, cache_dir=out / "errors",
                                symmetric=symmetric,
                                progress=lambda done, total: prog.update(task, completed=done, total=total))
    bop.write_json(out / "scores.json", scores.to_json())
    _print(scores, out)


def _print(scores: bop19.Scores, out: Path) -> None:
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
    con.print(f"wrote {out / 'scores.json'}")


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


def main() -> None:
    """Console entry point."""
    run(app, "evaluate")
