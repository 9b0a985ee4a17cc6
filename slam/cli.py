"""``slam``: object-SLAM refinement of single-view poses (PrimA6D++ Sec. III-C).

    slam refine --dataset DIR --split test --results single.csv [--uncertainty FILE] --out refined.csv
                [--mode isam2|batch] [--robust none|huber|cauchy] [--camera-noise fk[:DEG]|fixed[:DEG,MM]]
                [--config configs/slam/default.yaml] [--set KEY=VALUE ...]
    slam simulate --out DIR [--dataset SCAN_DATASET] [--scenes N --n-objects N --frames F] [noise options]
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from prima6d_common.cli import OptionError, parse_sets, renamed, run
from prima6d_common.progress import progress

from .config import ConfigError

app = typer.Typer(help="Object-SLAM refinement of PrimA6D++ poses with gtsam.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)


@app.callback()
def _root() -> None:
    """See the subcommands."""


@app.command("info")
def info() -> None:
    """Print the versions of the libraries this package runs on."""
    from importlib.metadata import version

    import gtsam

    typer.echo(f"gtsam {version('gtsam')} (iSAM2: {hasattr(gtsam, 'ISAM2')})")


def parse_camera_noise(spec: str) -> dict[str, object]:
    """Config overrides of ``--camera-noise``: ``fk`` | ``fk:JOINT_SIGMA_DEG`` | ``fixed`` |
    ``fixed:ROT_SIGMA_DEG,TRANS_SIGMA_MM``. Raises typer.BadParameter."""
    mode, _, arg = spec.partition(":")
    try:
        if mode == "fk":
            return {"camera.noise": "fk", **({"camera.joint_sigma_deg": float(arg)} if arg else {})}
        if mode == "fixed":
            out: dict[str, object] = {"camera.noise": "fixed"}
            if arg:
                r, t = (float(x) for x in arg.split(","))
                out |= {"camera.rot_sigma_deg": r, "camera.trans_sigma_mm": t}
            return out
    except ValueError:
        pass
    raise typer.BadParameter(f"{spec!r}: expected fk, fk:JOINT_SIGMA_DEG, fixed or fixed:ROT_DEG,TRANS_MM",
                             param_hint="--camera-noise")


@app.command("refine")
def refine(
    dataset: Annotated[Path | None, typer.Option("--dataset", show_default=False,
                                                 help="BOP dataset folder (scan scenes; required).")] = None,
    results: Annotated[Path | None, typer.Option("--results", show_default=False, help="Single-view results "
                                                 "(BOP CSV or JSON; required).")] = None,
    out: Annotated[Path | None, typer.Option("--out", show_default=False, help="Refined results, "
                                             "METHOD_DATASET-SPLIT.csv; also writes X.world.json and "
                                             "X.jitter.json beside it (required).")] = None,
    split: Annotated[str, typer.Option("--split")] = "test",
    uncertainty: Annotated[Path | None, typer.Option("--uncertainty", help="Uncertainty sidecar (default: "
                                                     "RESULTS stem + .uncertainty.json when it exists).")] = None,
    mode: Annotated[str | None, typer.Option("--mode", help="isam2 (one update per frame) or batch (LM).")] = None,
    robust: Annotated[str | None, typer.Option("--robust", help="none, huber or cauchy.")] = None,
    camera_noise: Annotated[str | None, typer.Option("--camera-noise", help="fk[:JOINT_SIGMA_DEG] or "
                                                     "fixed[:ROT_SIGMA_DEG,TRANS_SIGMA_MM].")] = None,
    config: Annotated[Path | None, typer.Option("--config", help="configs/slam/NAME.yaml")] = None,
    sets: Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help="Config override "
                                                   "(repeat), e.g. association.gate=0.3.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar and no table.")] = False,
    old_data: Annotated[Path | None, typer.Option("--data", hidden=True, help="Old name of --dataset.")] = None,
) -> None:
    """Refine single-view object poses over robot scan sequences with a factor graph."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    from .config import load_config
    from .refine import refine_dataset

    data = renamed(dataset, old_data, "--dataset", "--data", required=True)
    for value, name in ((results, "--results"), (out, "--out")):
        if value is None:
            raise OptionError(name, "missing (a required option)")
    if mode not in (None, "isam2", "batch"):
        raise typer.BadParameter(f"{mode!r}: expected isam2 or batch", param_hint="--mode")
    if robust not in (None, "none", "huber", "cauchy"):
        raise typer.BadParameter(f"{robust!r}: expected none, huber or cauchy", param_hint="--robust")
    overrides: dict[str, object] = {**parse_sets(sets), **{k: v for k, v in (("solver.mode", mode),
                                                                             ("robust.kernel", robust)) if v}}
    if camera_noise is not None:
        overrides |= parse_camera_noise(camera_noise)
    cfg = load_config(config, **overrides)
    with progress(TextColumn("[bold]frames"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  disable=quiet, name="frames") as prog:
        task = prog.add_task("refine", total=None)
        rep = refine_dataset(data, split, results, out, cfg, uncertainty=uncertainty,
                             progress=lambda done, total: prog.update(task, completed=done, total=total))
    con = Console(width=140)
    if not quiet:
        _print_jitter(con, rep.jitter_rows)
    n_lm = sum(len(r.landmarks) for r in rep.scenes.values())
    unc = f", uncertainty {rep.uncertainty}" if rep.uncertainty else ", no uncertainty sidecar"
    con.print(f"{cfg.solver.mode} ({cfg.robust.kernel} kernel{unc}): {len(rep.scenes)} scenes, {n_lm} landmarks; "
              f"wrote {rep.n_estimates} estimates to {rep.out}, {rep.world.name}, {rep.jitter.name}",
              soft_wrap=True)


def _print_jitter(con, rows: list[dict]) -> None:
    from rich.table import Table

    from .refine import format_spread, jitter_summary

    has_online = any("online" in r for r in rows)
    table = Table(title="jitter of world-frame poses over the frames (RMS about the mean; rotation about "
                        "constrained axes)")
    for col in ("scene", "obj", "lm", "form", "views", "before mm", "before deg", "after mm", "after deg",
                *(("online mm", "online deg") if has_online else ())):
        table.add_column(col, justify="left" if col == "form" else "right")
    for r in rows:
        cells = [*format_spread(r["before"]), *format_spread(r["after"])]
        if has_online:
            cells += list(format_spread(r.get("online")))
        table.add_row(str(r["scene_id"]), str(r["obj_id"]), str(r["landmark"]), r["form"], str(r["n_obs"]), *cells)
    summ = jitter_summary(rows)
    if summ:
        cells = [*format_spread(summ.get("before")), *format_spread(summ.get("after"))]
        if has_online:
            cells += list(format_spread(summ.get("online")))
        table.add_row("median", "", "", "", "", *cells, style="bold")
    con.print(table)


@app.command("simulate")
def simulate(
    out: Annotated[Path, typer.Option("--out", help="Output dataset folder (JSON only) with the results CSV.")],
    dataset: Annotated[Path | None, typer.Option("--dataset", help="Take the scenes' ground truth from this BOP "
                                                 "dataset (e.g. a datagen scan) instead of synthetic scenes.")
                       ] = None,
    split: Annotated[str, typer.Option("--split")] = "test",
    scenes: Annotated[int, typer.Option("--scenes", min=1, help="Synthetic scenes.")] = 1,
    n_objects: Annotated[int | None, typer.Option("--n-objects", min=1, show_default=False,
                                                  help="Object instances per synthetic scene (default: 6).")] = None,
    frames: Annotated[int, typer.Option("--frames", min=2, help="Frames per synthetic scene.")] = 30,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    rot_noise: Annotated[float, typer.Option("--rot-noise-deg", min=0)] = 3.0,
    trans_noise: Annotated[float, typer.Option("--trans-noise-mm", min=0)] = 6.0,
    range_ratio: Annotated[float, typer.Option("--range-ratio", min=1, help="Translation noise along the "
                                               "line of sight / across it (a PnP pose's depth errs most).")] = 1.0,
    outlier_rate: Annotated[float, typer.Option("--outlier-rate", min=0, max=1)] = 0.0,
    outlier_deg: Annotated[float, typer.Option("--outlier-deg")] = 30.0,
    outlier_mm: Annotated[float, typer.Option("--outlier-mm", min=0)] = 0.0,
    flip_rate: Annotated[float, typer.Option("--flip-rate", min=0, max=1, help="Symmetric objects reported "
                                             "as a random symmetric equivalent.")] = 1.0,
    miss_rate: Annotated[float, typer.Option("--miss-rate", min=0, max=1)] = 0.0,
    joint_noise: Annotated[float, typer.Option("--joint-noise-deg", min=0)] = 0.02,
    method: Annotated[str, typer.Option("--method", help="METHOD of the results file name.")] = "sim",
    old_data: Annotated[Path | None, typer.Option("--data", hidden=True, help="Old name of --dataset.")] = None,
    old_objects: Annotated[int | None, typer.Option("--objects", min=1, hidden=True,
                                                    help="Old name of --n-objects.")] = None,
) -> None:
    """Simulated single-view results (and noisy joint readings) for `slam refine`."""
    import numpy as np

    from evaluation import bop

    from . import simulate as S

    data = renamed(dataset, old_data, "--dataset", "--data")
    objects = renamed(n_objects, old_objects, "--n-objects", "--objects") or 6
    if "_" in method or not method:
        raise typer.BadParameter(f"{method!r}: non-empty, without underscores", param_hint="--method")
    sim = S.SimConfig(rot_sigma_deg=rot_noise, trans_sigma_mm=trans_noise, range_ratio=range_ratio,
                      outlier_rate=outlier_rate,
                      outlier_deg=outlier_deg, outlier_mm=outlier_mm, flip_rate=flip_rate, miss_rate=miss_rate,
                      joint_sigma_deg=joint_noise)
    if data is not None:
        infos = bop.read_models_info(bop.models_dir(data) / "models_info.json")
        ids = bop.list_scenes(data, split)
        if not ids:
            raise bop.FormatError(bop.split_dir(data, split), None, "no scenes")
        sc = [S.scene_from_dataset(np.random.default_rng([seed, s]), bop.scene_dir(data, split, s), infos, sim)
              for s in ids]
        name = "".join(c for c in data.resolve().name.lower() if c.isalnum()) or "sim"
        res = S.write_simulation(out, sc, infos, split=split, dataset=name, method=method, models_src=data,
                                 scene_ids=ids)
    else:
        infos = S.synthetic_infos()
        sc = [S.synthetic_scene(np.random.default_rng([seed, s]), objects, frames, sim, infos=infos)
              for s in range(1, scenes + 1)]
        res = S.write_simulation(out, sc, infos, split=split, dataset="sim", method=method)
    n = sum(len(f.measurements) for s in sc for f in s.frames)
    typer.echo(f"wrote {len(sc)} scenes to {out / split} and {n} simulated estimates to {res}")


def main() -> None:
    """Console entry point."""
    run(app, "slam", extra=(ConfigError,))
