"""``datagen``: the command line of the data generator: object sets, ``render`` and
``scan`` (a thin layer over :func:`datagen.pipeline.generate`), ``augment``,
``primitives`` and ``gtinfo``. It parses options, shows progress and prints one line."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from evaluation import bop
from evaluation.geometry.symmetry import symmetry_class
from prima6d_common.cli import parse_obj_ids, parse_sets, renamed, run
from prima6d_common.progress import progress

from .config import ConfigError
from .objects import sets

app = typer.Typer(help="Synthetic BOP data generation.", no_args_is_help=True, add_completion=False,
                  pretty_exceptions_enable=False)
objects_app = typer.Typer(help="Object sets: builtin | lmo | tless | ycbv | PATH.", no_args_is_help=True)
app.add_typer(objects_app, name="objects")

SetOpt = Annotated[str | None, typer.Option("--objects", help="Object set: builtin, a BOP dataset name (lmo, tless, "
                                            "ycbv, ...) or a path (default: builtin).")]
OldSetOpt = Annotated[str | None, typer.Option("--set", hidden=True, help="Old name of --objects.")]
BopRootOpt = Annotated[Path | None, typer.Option("--bop-root", help="Folder holding BOP datasets "
                                                 "(default: $BOP_DATASETS).")]


@objects_app.command("list")
def objects_list(set_name: SetOpt = None, bop_root: BopRootOpt = None, old_set: OldSetOpt = None) -> None:
    """List the objects of a set with their size and symmetry class."""
    obj_set = sets.resolve(renamed(set_name, old_set, "--objects", "--set") or "builtin", bop_root)
    table = Table(title=f"object set '{obj_set.name}' ({obj_set.models_dir})")
    for col in ("id", "name", "symmetry", "diameter mm", "size x/y/z mm"):
        table.add_column(col, justify="right" if col in ("id", "diameter mm") else "left")
    for i in obj_set.obj_ids:
        info = obj_set.infos[i]
        table.add_row(str(i), obj_set.names[i], symmetry_class(info), f"{info.diameter:.1f}",
                      " x ".join(f"{s:.1f}" for s in info.size))
    Console(width=120).print(table)


@objects_app.command("export")
def objects_export(out: Annotated[Path, typer.Option("--out", help="Output folder (gets models/ "
                                                     "and models_eval/).")],
                   set_name: SetOpt = None, bop_root: BopRootOpt = None, old_set: OldSetOpt = None) -> None:
    """Write a set's BOP models folders (models/, models_eval/) to OUT."""
    obj_set = sets.resolve(renamed(set_name, old_set, "--objects", "--set") or "builtin", bop_root)
    sets.export(obj_set, out)
    n = len(obj_set.obj_ids)
    typer.echo(f"wrote {n} models of '{obj_set.name}' to {out / 'models'}"
               + (f" and {out / 'models_eval'}" if obj_set.models_eval_dir else ""))


def _generate(dataset: Path | None, old_out: Path | None, objects: str, obj_ids: list[str] | None, split: str,
              scenes: int, images_per_scene: int | None, config: Path | None, sets: list[str] | None,
              spp: int | None, width: int | None, height: int | None, seed: int, workers: int,
              scheduler: str | None, resume: bool, bop_root: Path | None, scan: bool) -> None:
    """``datagen render`` / ``scan``: :func:`datagen.pipeline.generate` with a progress bar."""
    import contextlib
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    from . import pipeline

    out = renamed(dataset, old_out, "--dataset", "--out", required=True)
    ids = parse_obj_ids(obj_ids)
    overrides = parse_sets(sets)
    for key, value in {"render.spp": spp, "camera.width": width, "camera.height": height,
                       "images_per_scene": images_per_scene}.items():
        if value is not None:  # the dedicated flags win over --set
            overrides[key] = value
    with contextlib.ExitStack() as stack:
        bar: list = []  # (progress, task, start, images shown), opened when rendering starts

        def tick(done: int, total: int) -> None:
            if not bar:
                prog = stack.enter_context(progress(
                    TextColumn("[bold]images"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.description}"), TimeElapsedColumn(), name="images"))
                bar.extend([prog, prog.add_task("", total=total), time.perf_counter(), 0])
            prog, task, start, shown = bar
            if done > shown:
                bar[3] = done
                prog.update(task, advance=done - shown,
                            description=f"{pipeline.elapsed_rate(start, done):.2f} img/s")

        s = pipeline.generate(out, objects, ids, split, scenes, config, overrides=overrides,
                              seed=seed, workers=workers, scheduler=scheduler, resume=resume,
                              bop_root=bop_root, scan=scan, progress=tick)
    for w in s.warnings:
        typer.echo(f"datagen: warning: {w}", err=True)
    msg = f"wrote {s.images} images in {s.scenes} scenes to {s.split_dir}"
    if s.targets is not None:
        msg += (f"; {s.targets} target instances in {bop.targets_path(out, split).name} "
                f"(images: {bop.targets_path(out, split, protocol='bop24').name})")
    typer.echo(msg)


DatasetOpt = Annotated[Path | None, typer.Option("--dataset", help="Dataset folder (BOP layout) to write "
                                                  "(required).", show_default=False)]
OldOutOpt = Annotated[Path | None, typer.Option("--out", hidden=True, help="Old name of --dataset.")]
ObjectsOpt = Annotated[str, typer.Option("--objects", help="Object set: builtin, lmo, tless, ycbv, ... or a path.")]
ObjIdsOpt = Annotated[list[str] | None, typer.Option("--obj-ids", metavar="IDS", help="Subset of object ids: 10,5 or repeated.")]
SetsOpt = Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help="Config override KEY=VALUE (repeat), e.g. "
                                                   "render.spp=16.")]
ScenesOpt = Annotated[int, typer.Option("--scenes", min=1)]
ConfigOpt = Annotated[Path | None, typer.Option("--config", help="configs/datagen/NAME.yaml")]
SppOpt = Annotated[int | None, typer.Option("--spp", min=1, help="Samples per pixel.")]
WidthOpt = Annotated[int | None, typer.Option("--width", min=16)]
HeightOpt = Annotated[int | None, typer.Option("--height", min=16)]
SeedOpt = Annotated[int, typer.Option("--seed")]
WorkersOpt = Annotated[int, typer.Option("--workers", min=1, help="Dask worker processes (1 = in process).")]
SchedulerOpt = Annotated[str | None, typer.Option("--scheduler", help="Existing Dask scheduler tcp://HOST:PORT.")]
ResumeOpt = Annotated[bool, typer.Option("--resume", help="Skip complete scenes, redo unfinished ones.")]


@app.command("render")
def render(dataset: DatasetOpt = None, objects: ObjectsOpt = "builtin", obj_ids: ObjIdsOpt = None,
           split: Annotated[str, typer.Option("--split")] = "train_pbr", scenes: ScenesOpt = 1,
           images_per_scene: Annotated[int | None, typer.Option("--images-per-scene", min=1)] = None,
           config: ConfigOpt = None, sets: SetsOpt = None, spp: SppOpt = None, width: WidthOpt = None,
           height: HeightOpt = None, seed: SeedOpt = 0, workers: WorkersOpt = 1, scheduler: SchedulerOpt = None,
           resume: ResumeOpt = False, bop_root: BopRootOpt = None, old_out: OldOutOpt = None) -> None:
    """Render physically based RGB-D scenes with all labels into a BOP dataset."""
    _generate(dataset, old_out, objects, obj_ids, split, scenes, images_per_scene, config, sets, spp, width, height,
              seed, workers, scheduler, resume, bop_root, scan=False)


@app.command("scan")
def scan(dataset: DatasetOpt = None, objects: ObjectsOpt = "builtin", obj_ids: ObjIdsOpt = None,
         split: Annotated[str, typer.Option("--split")] = "test", scenes: ScenesOpt = 1,
         frames: Annotated[int | None, typer.Option("--frames", min=2, help="Frames per scan.")] = None,
         config: ConfigOpt = None, sets: SetsOpt = None, spp: SppOpt = None, width: WidthOpt = None,
         height: HeightOpt = None, seed: SeedOpt = 0, workers: WorkersOpt = 1, scheduler: SchedulerOpt = None,
         resume: ResumeOpt = False, bop_root: BopRootOpt = None, old_out: OldOutOpt = None) -> None:
    """Robot-arm scan sequences (Franka Panda, camera on the flange) with scene_robot.json."""
    _generate(dataset, old_out, objects, obj_ids, split, scenes, frames, config, sets, spp, width, height, seed,
              workers, scheduler, resume, bop_root, scan=True)


@app.command("augment")
def augment(
    dataset: Annotated[Path, typer.Option("--dataset", help="BOP dataset folder.")],
    split: Annotated[str, typer.Option("--split")] = "train_pbr",
    out_split: Annotated[str | None, typer.Option("--out-split", help="Default: SPLIT_aug.")] = None,
    config: Annotated[Path, typer.Option("--config", help="configs/augment/NAME.yaml")] = Path(
        "configs/augment/default.yaml"),
    sets: Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help="Config override KEY=VALUE (repeat).")] = None,
    seed: SeedOpt = 0,
) -> None:
    """Offline photometric augmentation of a split into a new split (labels linked)."""
    from .augment_dataset import augment_split

    with progress(name="scenes") as prog:
        task = prog.add_task("scenes", total=None)
        try:
            n = augment_split(dataset, split, out_split or f"{split}_aug", config, seed, overrides=parse_sets(sets),
                              progress=lambda done, total: prog.update(task, completed=done, total=total))
        except ValueError as e:  # the augmentation config names its file and field
            if isinstance(e, bop.FormatError):
                raise
            raise ConfigError(str(e)) from None
    typer.echo(f"wrote {n} augmented images to {dataset / (out_split or split + '_aug')}")


@app.command("primitives")
def primitives(
    dataset: Annotated[Path, typer.Option("--dataset", help="BOP dataset folder.")],
    split: Annotated[str, typer.Option("--split", help="Split folder, e.g. train or test.")] = "train",
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Re-render existing primitive images.")] = False,
) -> None:
    """Render primitive_x|y|z images for an existing BOP dataset from its scene_gt."""
    from .primitives import write_primitives

    with progress(name="scenes") as prog:
        task = prog.add_task("scenes", total=None)
        n = write_primitives(dataset, split, overwrite,
                             progress=lambda done, total: prog.update(task, completed=done, total=total))
    typer.echo(f"wrote primitives of {n} instances to {dataset / split}")


@app.command("gtinfo")
def gtinfo(
    dataset: Annotated[Path, typer.Option("--dataset", help="BOP dataset folder.")],
    split: Annotated[str, typer.Option("--split", help="Split folder, e.g. test or train.")],
    delta: Annotated[float, typer.Option("--delta", min=0.0, help="Visibility tolerance in mm (bop_toolkit: 15).")] = 15.0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Recompute scenes that are already complete.")] = False,
) -> None:
    """Masks, visible masks and scene_gt_info.json of an existing BOP split from its
    scene_gt (bop_toolkit's calc_gt_masks + calc_gt_info; depth/ where present)."""
    from .gtinfo import write_gt_info

    with progress(name="images") as prog:
        task = prog.add_task("images", total=None)
        s = write_gt_info(dataset, split, delta, overwrite,
                          progress=lambda done, total: prog.update(task, completed=done, total=total))
    msg = f"wrote masks and gt_info of {s.instances} instances in {s.images} images ({s.scenes_written} scenes) " \
          f"to {dataset / split}"
    if s.scenes_skipped:
        msg += f"; skipped {s.scenes_skipped} complete scenes (--overwrite recomputes them)"
    typer.echo(msg)


def main() -> None:
    """Console entry point."""
    run(app, "datagen", extra=(ConfigError,))
