"""``model``: train PrimA6D++ on a BOP dataset and predict poses with uncertainty."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from evaluation.geometry.primitive import SIGMA_ICP, SIGMA_O
from prima6d_common.cli import OptionError, parse_obj_ids, parse_sets, renamed, run
from prima6d_common.config import ConfigError
from prima6d_common.progress import progress

from .config import DETECTIONS, POSE_FIT, POSE_FITS

app = typer.Typer(help="PrimA6D++ pose network: training and inference.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)

DatasetOpt = Annotated[Path | None, typer.Option("--dataset", help="BOP dataset folder (required).",
                                                  show_default=False)]
OldDataOpt = Annotated[Path | None, typer.Option("--data", hidden=True, help="Old name of --dataset.")]
# --run-dir: the same option under torchrun, whose own parser takes --run for its --run-path
RunOpt = Annotated[Path | None, typer.Option("--run", "--run-dir", help="Run folder (weights, checkpoints, logs) "
                                             "(required; --run-dir under torchrun).", show_default=False)]
ObjIdsOpt = Annotated[list[str] | None, typer.Option("--obj-ids", metavar="IDS", help="Object ids: 10,5 or repeated "
                                                     "(default: all).")]
OldObjectsOpt = Annotated[str | None, typer.Option("--objects", hidden=True, help="Old name of --obj-ids.")]
DeviceOpt = Annotated[str, typer.Option("--device", help="auto (CUDA when present, else CPU), cpu, cuda:0, ...")]


@app.callback()
def _root() -> None:
    """See the subcommands."""


@app.command("info")
def info() -> None:
    """Print the versions of the libraries this package runs on."""
    import torch

    cuda = torch.cuda.is_available()
    typer.echo(f"torch {torch.__version__}, CUDA {'available' if cuda else 'not available'}, "
               f"{torch.get_num_threads()} CPU threads")


@app.command("train")
def train(
    dataset: DatasetOpt = None,
    run_dir: RunOpt = None,
    obj_ids: ObjIdsOpt = None,
    split: Annotated[str, typer.Option("--split")] = "train_pbr",
    config: Annotated[Path | None, typer.Option("--config", help="configs/model/NAME.yaml "
                                                "(default: the paper's settings).")] = None,
    sets: Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help="Config override KEY=VALUE (repeat), e.g. "
                                                   "train.batch_size=16.")] = None,
    epochs: Annotated[int | None, typer.Option("--epochs", min=1, help="Override train.epochs.")] = None,
    segnet: Annotated[bool | None, typer.Option("--segnet/--no-segnet", help="Train the segmentation "
                                                "network (default: seg.enabled of the config).")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue from the last finished epoch.")] = False,
    device: DeviceOpt = "auto",
    old_data: OldDataOpt = None,
    old_out: Annotated[Path | None, typer.Option("--out", hidden=True, help="Old name of --run.")] = None,
    old_objects: OldObjectsOpt = None,
) -> None:
    """Train one pose network per object (and the segmentation network). Under torchrun,
    every process takes a share of each batch (DistributedDataParallel)."""
    import os

    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

    from . import train as T
    from .config import load_config
    from .data import object_diameters

    data = renamed(dataset, old_data, "--dataset", "--data", required=True)
    out = renamed(run_dir, old_out, "--run", "--out", required=True)
    ids = parse_obj_ids(renamed(obj_ids, old_objects, "--obj-ids", "--objects"))
    cfg = load_config(config, **{**parse_sets(sets), **({"train.epochs": epochs} if epochs else {})})
    ids = ids or sorted(object_diameters(data))
    rank0 = int(os.environ.get("RANK", "0")) == 0
    with progress(TextColumn("[bold]{task.fields[name]}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.description}"), TimeRemainingColumn(), disable=not rank0,
                  name="training") as prog:
        tasks: dict[str, int] = {}

        def tick(name: str, done: int, total: int, m: dict[str, float]) -> None:
            if name not in tasks:
                tasks[name] = prog.add_task("", total=total, name=name)
            desc = f"loss {m['loss']:.3f}" if "loss" in m else " ".join(f"{k} {v:.4g}" for k, v in m.items())
            if "kp_err_x" in m:
                desc += (f" rec {m['rec']:.3f} kp {m['kp_err_x']:.1f}/{m['kp_err_y']:.1f}/{m['kp_err_z']:.1f} px"
                         f" sigma {m['sigma_x']:.2f}/{m['sigma_y']:.2f}/{m['sigma_z']:.2f}")
            prog.update(tasks[name], completed=done, total=total, description=desc)

        T.train(data, split, ids, cfg, out, resume=resume, device=device, segnet=segnet, progress=tick)
    if rank0:
        typer.echo(f"trained objects {','.join(map(str, ids))}; weights in {out}")


@app.command("predict")
def predict(
    dataset: DatasetOpt = None,
    run_dir: Annotated[Path | None, typer.Option("--run", help="Run folder of `model train` (required).",
                                                 show_default=False)] = None,
    out: Annotated[Path | None, typer.Option("--out", show_default=False, help="Results CSV (BOP19: METHOD_DATASET-SPLIT.csv); the "
                                      "uncertainty sidecar goes beside it (required).")] = None,
    split: Annotated[str, typer.Option("--split")] = "test",
    detections: Annotated[str, typer.Option("--detections", help="segnet (the run's segmentation network) or gt "
                                            "(the visible masks of the ground truth).")] = DETECTIONS,
    sigma_o: Annotated[float | None, typer.Option("--sigma-o", min=0.0, help="An axis is valid when sigma < this "
                                                  f"(default: the threshold calibrated at training, else {SIGMA_O}).")
                       ] = None,
    icp: Annotated[bool, typer.Option("--icp", help="Refine with point-to-plane ICP on depth.")] = False,
    sigma_icp: Annotated[float, typer.Option("--sigma-icp", min=0.0, help="ICP only when "
                                             "||sigma_valid|| < this.")] = SIGMA_ICP,
    obj_ids: Annotated[list[str] | None, typer.Option("--obj-ids", metavar="IDS", help="Object ids: 10,5 or repeated "
                                                      "(default: those of the run).")] = None,
    fit: Annotated[str, typer.Option("--fit", help="box (PnP, then the pose that fits the keypoints and fills the "
                                     "detection's box) or pnp (PnP alone, as the paper).")] = POSE_FIT,
    device: DeviceOpt = "auto",
    old_data: OldDataOpt = None,
    old_weights: Annotated[Path | None, typer.Option("--weights", hidden=True, help="Old name of --run.")] = None,
    old_objects: OldObjectsOpt = None,
) -> None:
    """Estimate poses with per-axis uncertainty: detections, crops, primitives, keypoints,
    Algorithm 1, PnP (and ICP)."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    from evaluation.bop import uncertainty_path

    from .predict import predict as run_predict

    data = renamed(dataset, old_data, "--dataset", "--data", required=True)
    weights = renamed(run_dir, old_weights, "--run", "--weights", required=True)
    if out is None:
        raise OptionError("--out", "missing (a required option)")
    ids = parse_obj_ids(renamed(obj_ids, old_objects, "--obj-ids", "--objects"))
    if detections not in ("segnet", "gt"):
        raise OptionError("--detections", f"{detections!r}: expected segnet or gt")
    if fit not in POSE_FITS:
        raise OptionError("--fit", f"{fit!r}: expected {' or '.join(POSE_FITS)}")
    with progress(TextColumn("[bold]images"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  name="images") as prog:
        task = prog.add_task("", total=None)
        s = run_predict(data, split, weights, out, detections, sigma_o, icp, sigma_icp, device, ids,
                        progress=lambda d, t: prog.update(task, completed=d, total=t), fit=fit)
    used = ", ".join(f"{o}: {v:.3g}" for o, v in s["sigma_o"].items())
    typer.echo(f"{s['estimates']} estimates from {s['detections']} detections in {s['images']} images"
               + (f" ({s['refined']} refined by ICP)" if icp else "")
               + f"; sigma_o {used}; networks {s['crops_per_s']:.1f} crops/s; wrote {out} and {uncertainty_path(out)}")


@app.command("calibrate")
def calibrate(
    dataset: DatasetOpt = None,
    run_dir: Annotated[Path | None, typer.Option("--run", help="Run folder of `model train` (required).",
                                                 show_default=False)] = None,
    split: Annotated[str, typer.Option("--split", help="dataset: the split whose GT instances are "
                                       "calibrated on; online: the split of the background images.")] = "train_pbr",
    on: Annotated[str, typer.Option("--on", help="dataset (GT instances of --split, cropped as predict "
                                    "crops a GT detection) or online (held-out renders).")] = "dataset",
    crops: Annotated[int | None, typer.Option("--crops", min=1, help="Crops (dataset: at most; default: the "
                                              "run's train.calibrate, else 256).")] = None,
    obj_ids: Annotated[list[str] | None, typer.Option("--obj-ids", metavar="IDS", help="Object ids: 10,5 or repeated "
                                                      "(default: those of the run).")] = None,
    fit: Annotated[str, typer.Option("--fit", help="The pose fit scored: box or pnp (as model predict).")] = POSE_FIT,
    device: DeviceOpt = "auto",
) -> None:
    """Calibrate sigma_o again for a trained run, on another split or source: the threshold
    with the best held-out (AR_mssd + AR_mspd) / 2, written into each model.pt (predict's
    default) and RUN/obj_OBJID/calibration.json."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn

    from .calibrate import calibrate_run
    from .config import CALIBRATION_SOURCES
    from .train import resolve_device

    for opt, value in (("--dataset", dataset), ("--run", run_dir)):
        if value is None:
            raise OptionError(opt, "missing (a required option)")
    if on not in CALIBRATION_SOURCES:
        raise OptionError("--on", f"{on!r}: expected {' or '.join(CALIBRATION_SOURCES)}")
    if fit not in POSE_FITS:
        raise OptionError("--fit", f"{fit!r}: expected {' or '.join(POSE_FITS)}")
    ids = parse_obj_ids(obj_ids)
    with progress(TextColumn("[bold]{task.fields[name]}"), BarColumn(), MofNCompleteColumn(),
                  name="calibration") as prog:
        tasks: dict[str, int] = {}

        def tick(name: str, done: int, total: int, m: dict[str, float]) -> None:
            if name not in tasks:
                tasks[name] = prog.add_task("", total=total, name=name)
            prog.update(tasks[name], completed=done, total=total)

        cals = calibrate_run(run_dir, dataset, split, ids, crops, on, fit, resolve_device(device), tick)
    for o, c in cals.items():
        typer.echo(f"obj {o}: sigma_o {c['sigma_o']:.4g} on {c['n']} {on} crops of {split} "
                   f"(score {c['score']:.3f}, every axis {c['score_all_axes']:.3f})")


def main() -> None:
    """Console entry point."""
    from .train import RunMismatchError

    run(app, "model", extra=(ConfigError, RunMismatchError))


if __name__ == "__main__":
    main()
