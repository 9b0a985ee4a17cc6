"""Object models: ``models_info.json`` and ``obj_OBJID.ply`` (mm).

``models_info.json`` maps an object id to ``diameter``, ``min_x|y|z``, ``size_x|y|z``
and the optional ``symmetries_discrete`` (list of row-major 4x4, t in mm) and
``symmetries_continuous`` (list of ``{axis, offset}``), as in bop_toolkit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from numba import njit
from scipy.spatial import ConvexHull, QhullError

from .atomic import write_bytes, write_json
from .validate import (
    FormatError,
    as_array,
    as_float,
    check_rotation,
    int_key,
    load_json,
    require,
)


@dataclass(frozen=True)
class ContinuousSymmetry:
    """Rotation by any angle about ``axis`` (3,) through the point ``offset`` (3,), mm."""

    axis: np.ndarray
    offset: np.ndarray


@dataclass(frozen=True)
class ModelInfo:
    """One entry of ``models_info.json``.

    diameter: max. distance between two model vertices (mm).
    min: (3,) min. x, y, z of the model (mm); size: (3,) extent along x, y, z (mm).
    symmetries_discrete: (n, 4, 4) transforms mapping the model onto itself (t in mm),
        without the identity.
    symmetries_continuous: continuous rotational symmetries.
    """

    diameter: float
    min: np.ndarray
    size: np.ndarray
    symmetries_discrete: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    symmetries_continuous: tuple[ContinuousSymmetry, ...] = ()

    @property
    def is_symmetric(self) -> bool:
        """True when the model has any discrete or continuous symmetry."""
        return len(self.symmetries_discrete) > 0 or len(self.symmetries_continuous) > 0


def model_path(models_dir: str | Path, obj_id: int) -> Path:
    """``models_dir/obj_OBJID.ply`` with a 6-digit id."""
    return Path(models_dir) / f"obj_{obj_id:06d}.ply"


def read_models_info(path: str | Path) -> dict[int, ModelInfo]:
    """Read ``models_info.json`` into ``{obj_id: ModelInfo}``."""
    path = Path(path)
    data = load_json(path)
    if not isinstance(data, dict):
        raise FormatError(path, None, "expected a JSON object keyed by object id")
    infos = {}
    for key, entry in data.items():
        obj_id = int_key(key, path)
        infos[obj_id] = _parse_info(entry, path, key)
    return infos


def _parse_info(entry: object, path: Path, f: str) -> ModelInfo:
    diameter = as_float(require(entry, "diameter", path, f), path, f"{f}.diameter", positive=True)
    mins = [as_float(require(entry, f"min_{a}", path, f), path, f"{f}.min_{a}") for a in "xyz"]
    sizes = [as_float(require(entry, f"size_{a}", path, f), path, f"{f}.size_{a}") for a in "xyz"]
    disc = entry.get("symmetries_discrete", [])  # type: ignore[union-attr]
    if not isinstance(disc, list):
        raise FormatError(path, f"{f}.symmetries_discrete", "expected a list of 4x4 matrices")
    mats = []
    for i, m in enumerate(disc):
        fi = f"{f}.symmetries_discrete[{i}]"
        T = as_array(m, (4, 4), path, fi)
        check_rotation(T[:3, :3], path, fi)
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise FormatError(path, fi, "last row must be [0, 0, 0, 1]")
        mats.append(T)
    cont = entry.get("symmetries_continuous", [])  # type: ignore[union-attr]
    if not isinstance(cont, list):
        raise FormatError(path, f"{f}.symmetries_continuous", "expected a list of {axis, offset}")
    syms = []
    for i, s in enumerate(cont):
        fi = f"{f}.symmetries_continuous[{i}]"
        axis = as_array(require(s, "axis", path, fi), (3,), path, f"{fi}.axis")
        if np.linalg.norm(axis) < 1e-9:
            raise FormatError(path, f"{fi}.axis", "zero vector")
        offset = as_array(require(s, "offset", path, fi), (3,), path, f"{fi}.offset")
        syms.append(ContinuousSymmetry(axis=axis, offset=offset))
    return ModelInfo(
        diameter=diameter,
        min=np.array(mins),
        size=np.array(sizes),
        symmetries_discrete=np.array(mats).reshape(-1, 4, 4),
        symmetries_continuous=tuple(syms),
    )


def info_to_json(info: ModelInfo) -> dict:
    """The ``models_info.json`` entry of ``info`` (plain Python types)."""
    out: dict = {"diameter": float(info.diameter)}
    for i, a in enumerate("xyz"):
        out[f"min_{a}"] = float(info.min[i])
        out[f"size_{a}"] = float(info.size[i])
    if len(info.symmetries_discrete):
        out["symmetries_discrete"] = [T.reshape(16).tolist() for T in info.symmetries_discrete]
    if info.symmetries_continuous:
        out["symmetries_continuous"] = [
            {"axis": s.axis.tolist(), "offset": s.offset.tolist()} for s in info.symmetries_continuous
        ]
    return out


def write_models_info(path: str | Path, infos: dict[int, ModelInfo]) -> None:
    """Write ``{obj_id: ModelInfo}`` as ``models_info.json`` (atomically)."""
    write_json(path, {int(k): info_to_json(v) for k, v in infos.items()})


@njit(cache=True, nogil=True)
def _max_pair_distance(P, r):
    """Max. distance between two rows of P (n, 3), sorted by decreasing distance r (n,) to
    some centre: a pair (i, j) is skipped once r[i] + r[j] (its upper bound) cannot beat
    the best so far."""
    best = 0.0
    for i in range(P.shape[0]):
        if r[i] + r[0] <= best:
            break
        for j in range(i + 1, P.shape[0]):
            if r[i] + r[j] <= best:
                break
            dx, dy, dz = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
            best = max(best, np.sqrt(dx * dx + dy * dy + dz * dz))
    return best


def diameter(vertices: np.ndarray) -> float:
    """Max. distance between two vertices, as bop_toolkit's calc_pts_diameter: over the
    convex-hull vertices, pairs pruned by their distance bound, without the pairwise matrix.

    Args:
        vertices: (n, 3) vertices, mm.

    Returns:
        The diameter, mm.
    """
    pts = np.asarray(vertices, dtype=np.float64)
    try:
        hull = pts[ConvexHull(pts).vertices] if len(pts) > 64 else pts
    except (QhullError, ValueError):  # degenerate (flat) point sets have no 3-D hull
        hull = pts
    r = np.linalg.norm(hull - 0.5 * (hull.min(axis=0) + hull.max(axis=0)), axis=1)
    order = np.argsort(-r, kind="stable")
    return float(_max_pair_distance(np.ascontiguousarray(hull[order]), r[order]))


def compute_model_info(
    vertices: np.ndarray,
    symmetries_discrete: np.ndarray | None = None,
    symmetries_continuous: tuple[ContinuousSymmetry, ...] = (),
) -> ModelInfo:
    """ModelInfo (``models_info.json`` entry) of a model.

    The diameter is the max. distance between two vertices (as bop_toolkit's
    calc_pts_diameter), computed exactly by :func:`diameter`.

    Args:
        vertices: (n, 3) model vertices, mm.
        symmetries_discrete: (k, 4, 4) discrete symmetry transforms (mm); None for none.
        symmetries_continuous: the continuous symmetries.

    Returns:
        Diameter, bounding box (min, size) in mm and the symmetries as given.
    """
    pts = np.asarray(vertices, dtype=np.float64)
    vmin, vmax = pts.min(axis=0), pts.max(axis=0)
    d = diameter(pts)
    disc = np.zeros((0, 4, 4)) if symmetries_discrete is None else np.asarray(symmetries_discrete)
    return ModelInfo(
        diameter=float(d), min=vmin, size=vmax - vmin,
        symmetries_discrete=disc.reshape(-1, 4, 4),
        symmetries_continuous=tuple(symmetries_continuous),
    )


def load_model(path: str | Path) -> trimesh.Trimesh:
    """Load a PLY model (mm) as a Trimesh, vertices kept as stored (no merging).

    Args:
        path: the model file (PLY, or another format trimesh reads by suffix).

    Returns:
        The mesh, vertices in mm.

    Raises:
        FormatError: a missing, unreadable, empty or non-finite mesh.
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "model file not found")
    try:
        mesh = trimesh.load(path, file_type=path.suffix.lstrip(".") or "ply", process=False, force="mesh")
    except Exception as e:  # trimesh raises many types on corrupt files
        raise FormatError(path, "mesh", f"unreadable mesh ({type(e).__name__}: {e})".splitlines()[0]) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) == 0:
        raise FormatError(path, "vertex", "mesh has no vertices")
    if len(mesh.faces) == 0:
        raise FormatError(path, "face", "mesh has no faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise FormatError(path, "vertex", "contains NaN or infinity")
    if mesh.faces.max() >= len(mesh.vertices) or mesh.faces.min() < 0:
        raise FormatError(path, "face", "vertex index out of range")
    return mesh


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def read_ply_vertices(path: str | Path) -> np.ndarray | None:
    """The vertex coordinates of a PLY file at the precision bop_toolkit's ``inout.load_ply``
    reads them: ASCII numbers parsed from their text as float64 (trimesh, and so
    :func:`load_model`, rounds ``float`` properties to float32 first, which moves MSSD
    and MSPD by up to ~1e-5), binary values as stored.

    Args:
        path: a PLY file whose first element is ``vertex`` (as BOP models).

    Returns:
        (n, 3) float64 mm in file order, or None for a layout this reader does not handle
        (another first element, list properties in the vertices): use load_model then.
    """
    data = Path(path).read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        return None
    body_start = data.index(b"\n", end) + 1
    fmt, n, props, element = None, 0, [], None
    for line in data[:end].decode("ascii", "replace").splitlines():
        w = line.split()
        if not w:
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "element":
            if element is None and w[1] != "vertex":
                return None
            element = w[1]
            if element == "vertex":
                n = int(w[2])
        elif w[0] == "property" and element == "vertex":
            if w[1] == "list" or w[1] not in _PLY_TYPES:
                return None
            props.append((w[2], _PLY_TYPES[w[1]]))
    names = [p for p, _ in props]
    if fmt is None or not all(c in names for c in "xyz"):
        return None
    if fmt == "ascii":
        lines = data[body_start:].split(b"\n", n)[:n]
        if len(lines) < n:
            return None
        try:  # numpy's parser rounds correctly (PyOS_string_to_double), as float() does
            pts = np.loadtxt(lines, usecols=[names.index(c) for c in "xyz"], dtype=np.float64, comments=None,
                             ndmin=2)
        except ValueError:
            return None
        return pts if pts.shape == (n, 3) else None
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    if order is None:
        return None
    dt = np.dtype([(p, order + t) for p, t in props])
    if len(data) - body_start < n * dt.itemsize:
        return None
    rec = np.frombuffer(data, dtype=dt, count=n, offset=body_start)
    return np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)


def save_model(
    path: str | Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    comments: tuple[str, ...] = (),
) -> None:
    """Write a binary little-endian PLY that bop_toolkit's ``load_ply`` reads.

    Types are restricted to those bop_toolkit parses (``float``, ``uchar``, ``int``).
    Same input, same bytes.

    Args:
        path: the PLY file (written atomically).
        vertices: (n, 3) vertex positions, mm.
        faces: (m, 3) vertex indices.
        normals: (n, 3) unit vertex normals, or None.
        colors: (n, 3) uint8 vertex colours, or None.
        comments: header comment lines.
    """
    v = np.asarray(vertices, dtype="<f4")
    fc = np.asarray(faces, dtype="<i4")
    if v.ndim != 2 or v.shape[1] != 3 or fc.ndim != 2 or fc.shape[1] != 3:
        raise ValueError("vertices and faces must be (n, 3) and (m, 3)")
    props = ["x", "y", "z"]
    cols = [v]
    dtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        props += ["nx", "ny", "nz"]
        dtype += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        cols.append(np.asarray(normals, dtype="<f4"))
    header = ["ply", "format binary_little_endian 1.0", *[f"comment {c}" for c in comments]]
    header.append(f"element vertex {len(v)}")
    header += [f"property float {p}" for p in props]
    if colors is not None:
        header += [f"property uchar {c}" for c in ("red", "green", "blue")]
        dtype += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    header += [f"element face {len(fc)}", "property list uchar int vertex_indices", "end_header"]
    rec = np.zeros(len(v), dtype=dtype)
    flat = np.concatenate(cols, axis=1)
    for i, name in enumerate(n for n, _ in dtype[: flat.shape[1]]):
        rec[name] = flat[:, i]
    if colors is not None:
        c = np.asarray(colors, dtype="u1")
        rec["red"], rec["green"], rec["blue"] = c[:, 0], c[:, 1], c[:, 2]
    frec = np.zeros(len(fc), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    frec["n"] = 3
    frec["i"] = fc
    data = ("\n".join(header) + "\n").encode("ascii") + rec.tobytes() + frec.tobytes()
    write_bytes(path, data)


__all__ = [
    "diameter",
    "ContinuousSymmetry",
    "ModelInfo",
    "compute_model_info",
    "info_to_json",
    "load_model",
    "model_path",
    "read_models_info",
    "read_ply_vertices",
    "save_model",
    "write_models_info",
]
