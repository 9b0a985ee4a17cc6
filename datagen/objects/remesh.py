"""Evaluation models made as BOP makes ``models_eval``: uniform resampling (MeshLab).

bop_toolkit's ``remesh_for_eval_cell=0.25.mlx``: remove unreferenced and duplicated
vertices and duplicate faces, Uniform Mesh Resampling (marching cubes on the signed
distance field, multisampled, offset 0, cell 0.25 mm) and Quadric Edge Collapse
Decimation to 2.5 % of the faces. The same filters run here through pymeshlab; the
cell defaults to 1 mm (16x less work) with the decimation target scaled by
(cell / 0.25)^2 so that the final vertex density matches BOP's.

The resampling's memory grows with the grid (bounding box / cell)^3 and, on some inputs,
without bound (measured: benchmarks/README.md, "datagen/objects/remesh.py"):
:func:`remesh_for_eval_limited` estimates the grid first and runs the filters in a child
process under a memory limit (:mod:`prima6d_common.limits`).
"""

from __future__ import annotations

import numpy as np
import pymeshlab

from prima6d_common.limits import BudgetError, check_budget, run_limited

BOP_CELL_MM = 0.25
BOP_TARGET_PERC = 0.025


def remesh_for_eval(vertices: np.ndarray, faces: np.ndarray, cell_mm: float = 1.0
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uniformly resample a mesh with the filters of the module docstring.

    Args:
        vertices: (n, 3) vertices, mm.
        faces: (m, 3) triangles.
        cell_mm: resampling cell, mm (BOP: 0.25).

    Returns:
        Vertices (k, 3) mm, faces (l, 3) and vertex normals (k, 3).
    """
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(vertices, np.float64),
                               face_matrix=np.asarray(faces, np.int32)))
    ms.meshing_remove_unreferenced_vertices()
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_duplicate_faces()
    ms.generate_resampled_uniform_mesh(
        cellsize=pymeshlab.PureValue(cell_mm), offset=pymeshlab.PureValue(0.0),
        mergeclosevert=True, discretize=False, multisample=True, absdist=False)
    perc = min(1.0, BOP_TARGET_PERC * (cell_mm / BOP_CELL_MM) ** 2)
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=0, targetperc=perc, qualitythr=0.5, preserveboundary=True, boundaryweight=1.0,
        preservenormal=True, preservetopology=False, optimalplacement=True, planarquadric=True,
        qualityweight=False, autoclean=True, selected=False)
    ms.meshing_remove_unreferenced_vertices()
    ms.compute_normal_per_vertex()
    m = ms.current_mesh()
    return m.vertex_matrix().copy(), m.face_matrix().copy(), m.vertex_normal_matrix().copy()


#: Memory per cell of the resampling grid, an upper bound of the peak RSS growth per grid
#: cell measured on built-in parts 1, 2, 6 and 8 at cells of 0.5 and 1 mm (35-86 bytes).
BYTES_PER_CELL = 96


def grid_cells(vertices: np.ndarray, cell_mm: float) -> tuple[int, int, int]:
    """The resampling grid's size: the bounding box in cells, plus a margin of 2 cells per
    side, as MeshLab pads it.

    Args:
        vertices: (n, 3) vertices, mm.
        cell_mm: resampling cell, mm.

    Returns:
        Cells per axis (x, y, z).
    """
    v = np.asarray(vertices, np.float64)
    size = v.max(axis=0) - v.min(axis=0)
    nx, ny, nz = (int(np.ceil(s / cell_mm)) + 4 for s in size)
    return nx, ny, nz


def check_remesh_budget(vertices: np.ndarray, cell_mm: float, name: str, limit_mb: int | None = None) -> None:
    """Refuse a resampling whose grid needs more memory than the limit.

    Args:
        vertices: (n, 3) vertices, mm.
        cell_mm: resampling cell, mm.
        name: the mesh, for the message.
        limit_mb: the limit, MB; None for that of :mod:`prima6d_common.limits`.

    Raises:
        BudgetError: one line naming ``name``: ``cell_mm`` is not a positive number, or the
            estimated grid memory exceeds the limit.
    """
    if not (np.isfinite(cell_mm) and cell_mm > 0):
        raise BudgetError(f"{name}: uniform resampling cell {cell_mm!r} mm must be a positive number")
    nx, ny, nz = grid_cells(vertices, cell_mm)
    cells = float(nx) * ny * nz
    check_budget(f"{name}: uniform resampling", cells * BYTES_PER_CELL / 2**20,
                 f"a grid of {nx} x {ny} x {nz} cells of {cell_mm:g} mm", limit_mb)


def remesh_for_eval_limited(vertices: np.ndarray, faces: np.ndarray, cell_mm: float = 1.0, *,
                            name: str, limit_mb: int | None = None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`remesh_for_eval` under a memory budget: the grid estimate first, then the
    work in a child process limited to ``limit_mb`` MB.

    Args:
        vertices: (n, 3) vertices, mm.
        faces: (m, 3) triangles.
        cell_mm: resampling cell, mm.
        name: the mesh, for the messages.
        limit_mb: the limit, MB; None for that of :mod:`prima6d_common.limits`.

    Returns:
        As :func:`remesh_for_eval`.

    Raises:
        BudgetError: one line naming ``name``, instead of growing without bound: the
            estimate is over the limit, or the child ran out of memory, died or failed.
    """
    check_remesh_budget(vertices, cell_mm, name, limit_mb)
    return run_limited(remesh_for_eval, vertices, faces, cell_mm, what=f"{name}: uniform resampling",
                       limit_mb=limit_mb)
