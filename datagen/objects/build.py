"""Developer tool: regenerate the built-in object set that ships as data.

    python -m datagen.objects.build            # rewrite datagen/objects/builtin/
    python -m datagen.objects.build --out DIR  # write DIR/models, DIR/models_eval

Users never run this: ``datagen objects`` and ``--objects builtin`` serve the committed
files (:func:`datagen.objects.sets.builtin_root`). The parts are CSG recipes
(``parts.py``, manifold3d) and their evaluation models are uniformly resampled
(``remesh.py``, pymeshlab), so the bytes depend on those libraries' versions:
``tests/datagen/test_builtin_build.py`` rebuilds the set under the locked versions and
requires the committed files exactly. After a deliberate change (a recipe, or a new
lock), rebuild, review the parts (``tests/datagen/test_builtin_objects.py``) and commit.

Each remeshing runs in a child process under the memory budget of
:mod:`prima6d_common.limits`, after an estimate of its grid (:func:`remesh.check_remesh_budget`).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import trimesh

from evaluation import bop
from prima6d_common.limits import BudgetError
from prima6d_common.tmpfiles import clean_stale, tmp_name

from . import parts as parts_module
from . import remesh as remesh_module
from .sets import builtin_root

#: Resampling cell (mm) of the built-in models_eval (BOP: 0.25; see remesh.py).
EVAL_CELL_MM = 1.0


def write_builtin(out: str | Path, cell_mm: float = EVAL_CELL_MM) -> Path:
    """Generate the built-in set into ``out/models`` and ``out/models_eval``.

    Each folder is written under a temporary name and renamed when complete (replacing an
    existing one); temporaries of killed earlier runs are removed first.

    Args:
        out: the output folder (created if needed).
        cell_mm: resampling cell of ``models_eval``, mm.

    Returns:
        ``out``.

    Raises:
        BudgetError: a remeshing would exceed, or exceeded, the memory budget.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clean_stale(out)
    parts = parts_module.builtin_parts()
    for sub, make in (("models", _export_cad), ("models_eval", _export_eval)):
        tmp = out / tmp_name(sub)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        infos = {}
        try:
            for p in parts:
                infos[p.obj_id] = make(p, tmp, cell_mm)
            bop.write_models_info(tmp / "models_info.json", infos)
            final = out / sub
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def _continuous(p: parts_module.Part) -> tuple[bop.ContinuousSymmetry, ...]:
    return tuple(bop.ContinuousSymmetry(axis=np.array(a, float), offset=np.zeros(3)) for a in p.continuous_axes)


def _stable_normals(n: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals rounded to 1e-7 (below float32's step at 1) and -0.0 made 0.0:
    the last bits of trimesh's averaged normals differ between CPUs (components of ~1e-16
    that are 0 in exact arithmetic), and the shipped files must be the same bytes anywhere."""
    return np.round(np.asarray(n, float), 7) + 0.0


def _export_cad(p: parts_module.Part, folder: Path, cell_mm: float) -> bop.ModelInfo:
    v, f = parts_module.mesh_arrays(p)
    normals = _stable_normals(trimesh.Trimesh(v, f, process=False).vertex_normals)
    bop.save_model(bop.model_path(folder, p.obj_id), v, f, normals, comments=(f"prima6d builtin {p.name}",))
    return bop.compute_model_info(v, p.symmetries_discrete, _continuous(p))


def _export_eval(p: parts_module.Part, folder: Path, cell_mm: float) -> bop.ModelInfo:
    v, f = parts_module.mesh_arrays(p)
    ve, fe, ne = remesh_module.remesh_for_eval_limited(v, f, cell_mm, name=f"built-in part {p.obj_id} ({p.name})")
    bop.save_model(bop.model_path(folder, p.obj_id), ve, fe, _stable_normals(ne),
                   comments=(f"prima6d builtin {p.name} (uniformly resampled, cell {cell_mm} mm)",))
    return bop.compute_model_info(ve, p.symmetries_discrete, _continuous(p))


def main(argv: list[str] | None = None) -> int:
    """Command line entry point; returns the exit status (2 when a remeshing is over budget)."""
    ap = argparse.ArgumentParser(prog="python -m datagen.objects.build", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None,
                    help=f"output folder (default: the shipped set, {builtin_root()})")
    ap.add_argument("--cell-mm", type=float, default=EVAL_CELL_MM, help="resampling cell of models_eval (mm)")
    a = ap.parse_args(argv)
    out = a.out or builtin_root()
    try:
        write_builtin(out, a.cell_mm)
    except BudgetError as e:
        print(f"datagen.objects.build: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(parts_module.builtin_parts_meta())} parts to {out}/models and {out}/models_eval")
    return 0


if __name__ == "__main__":
    sys.exit(main())
