"""``prima6d``: the toolkit's main job.

    prima6d demo [--config configs/demo/default.yaml] [--out out/demo] [--set KEY=VALUE ...]
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from prima6d_common.cli import parse_sets, run

from .config import ConfigError, load_config
from .demo import StageError

app = typer.Typer(help="PrimA6D++ toolkit: the whole chain on the built-in objects.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)


@app.callback()
def _root() -> None:
    """See the subcommands."""


@app.command("demo")
def demo(
    config: Annotated[Path | None, typer.Option("--config", help="configs/demo/NAME.yaml")] = Path(
        "configs/demo/default.yaml"),
    out: Annotated[Path, typer.Option("--out", help="Output folder: data, weights, results, scores, plots.")] = Path(
        "out/demo"),
    sets: Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help="Config override KEY=VALUE (repeat), e.g. "
                                                   "model.epochs=2.")] = None,
    only: Annotated[str | None, typer.Option("--only", help="Comma-separated stage names to run (default all): "
                                             "render, scan, train, predict-*, refine-*, evaluate-*, "
                                             "calibration.")] = None,
) -> None:
    """Render training data and robot scans of the built-in objects, train the pose networks, predict
    (RGB, RGB + ICP), refine with slam, evaluate, and print the table. A second run reuses what
    is complete."""
    from .demo import run as run_demo

    cfg = load_config(config, **parse_sets(sets or []))
    if run_demo(cfg, out, typer.echo, only.split(",") if only else None):
        typer.echo(f"wrote {out / 'report.md'} and {out / 'report.json'}")


def main() -> None:
    run(app, "prima6d", (ConfigError, StageError))


if __name__ == "__main__":
    main()
