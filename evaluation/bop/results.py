"""Pose estimates: BOP19 CSV and JSON results files, and the uncertainty sidecar.

CSV (bop_toolkit ``load_bop_results``): header ``scene_id,im_id,obj_id,score,R,t,time``,
then one row per estimate; R is 9 space-separated numbers (row-major), t 3 numbers in
mm, time the seconds spent on the whole image (the same for all rows of an image; -1
when unknown). File name ``METHOD_DATASET-SPLIT.csv``, METHOD without underscores.
JSON: a list of objects with the same keys (R and t as lists).

Uncertainty sidecar (this project), ``METHOD_DATASET-SPLIT.uncertainty.json``::

    {"results": "METHOD_DATASET-SPLIT.csv",
     "estimates": [{"row": 0, "scene_id": .., "im_id": .., "obj_id": ..,
                    "sigma": [sx, sy, sz], "valid_axes": [bool x3],
                    "sigma_valid_norm": float, "keypoints": 3x14x2 px}, ...]}

``row`` is the index of the estimate in the results file (header not counted).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import write_json, write_text
from .validate import (
    FormatError,
    as_array,
    as_float,
    as_int,
    check_rotation,
    load_json,
    require,
)

CSV_HEADER = "scene_id,im_id,obj_id,score,R,t,time"
_NAME_RE = re.compile(r"^(?P<method>[^_/]+)_(?P<dataset>[a-z0-9]+)-(?P<split>[a-z0-9]+(?:-[a-z0-9]+)?)$")


@dataclass(frozen=True)
class Estimate:
    """One pose estimate: R (3, 3), t (3,) mm model-to-camera; time in s per image."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time: float = -1.0


@dataclass(frozen=True)
class Uncertainty:
    """Per-estimate uncertainty of PrimA6D++.

    sigma: (3,) per-axis sigma = exp(log-sigma) for the x, y, z primitives.
    valid_axes: (3,) bool, sigma < sigma_o. sigma_valid_norm: ||sigma[valid]||
    (inf when no axis is valid). keypoints: (3, 14, 2) predicted keypoints in px.
    depth_refined: the pose was refined on the depth image (ICP); a pose from PnP on the
    keypoints alone knows the object's depth far worse than its image position
    (``slam``'s ``objects.range_ratio``). Optional in the file, false when absent.
    """

    scene_id: int
    im_id: int
    obj_id: int
    sigma: np.ndarray
    valid_axes: np.ndarray
    sigma_valid_norm: float
    keypoints: np.ndarray
    depth_refined: bool = False


def parse_results_name(path: str | Path) -> tuple[str, str, str]:
    """Parse a results file name ``METHOD_DATASET-SPLIT[-TYPE].csv|json``.

    Returns:
        (method, dataset, split).

    Raises:
        FormatError: the name does not match.
    """
    stem = Path(path).name
    for suffix in (".csv", ".json"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    m = _NAME_RE.match(stem)
    if not m:
        raise FormatError(path, "file name", "expected METHOD_DATASET-SPLIT.csv (METHOD without underscores)")
    return m["method"], m["dataset"], m["split"]


def results_name(method: str, dataset: str, split: str, ext: str = "csv") -> str:
    """The results file name ``METHOD_DATASET-SPLIT.ext``.

    Raises:
        ValueError: ``method`` is empty or contains an underscore.
    """
    if "_" in method or not method:
        raise ValueError(f"method name {method!r} must be non-empty and contain no underscore")
    return f"{method}_{dataset}-{split}.{ext}"


def _check_estimate(e: Estimate, path: Path, f: str) -> Estimate:
    check_rotation(e.R, path, f"{f}.R")
    return e


def read_results(path: str | Path) -> list[Estimate]:
    """Read a BOP19 results file (``.csv``, or ``.json`` list).

    Args:
        path: the results file.

    Returns:
        The estimates in file order (R (3, 3), t (3,) mm, time s).

    Raises:
        FormatError: a malformed file or field, or estimates of one image with
            different times (the BOP19 rule).
    """
    path = Path(path)
    if path.suffix == ".json":
        ests = _read_results_json(path)
    else:
        ests = _read_results_csv(path)
    times: dict[tuple[int, int], float] = {}
    for i, e in enumerate(ests):
        key = (e.scene_id, e.im_id)
        if key in times and abs(times[key] - e.time) > 1e-3:
            raise FormatError(path, f"row {i + 1}.time",
                              f"time {e.time} differs from {times[key]} of another estimate of "
                              f"scene {e.scene_id} image {e.im_id} (BOP19: one time per image)")
        times.setdefault(key, e.time)
    return ests


def _read_results_csv(path: Path) -> list[Estimate]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError(path, None, "file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise FormatError(path, None, f"cannot read ({e})") from None
    lines = text.splitlines()
    out = []
    for ln, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        if ln == 1 and line.strip().replace(" ", "") == CSV_HEADER:
            continue
        f = f"line {ln}"
        cells = line.split(",")
        if len(cells) != 7:
            raise FormatError(path, f, f"expected 7 comma-separated fields ({CSV_HEADER}), got {len(cells)}")
        try:
            nums_R = [float(x) for x in cells[4].split()]
            nums_t = [float(x) for x in cells[5].split()]
        except ValueError:
            raise FormatError(path, f"{f}.R/t", "expected space-separated numbers") from None
        e = Estimate(
            scene_id=_csv_int(cells[0], path, f"{f}.scene_id", 0),
            im_id=_csv_int(cells[1], path, f"{f}.im_id", 0),
            obj_id=_csv_int(cells[2], path, f"{f}.obj_id", 1),
            score=_csv_float(cells[3], path, f"{f}.score"),
            R=as_array(nums_R, (3, 3), path, f"{f}.R"),
            t=as_array(nums_t, (3,), path, f"{f}.t"),
            time=_csv_float(cells[6], path, f"{f}.time"),
        )
        out.append(_check_estimate(e, path, f))
    return out


def _csv_int(cell: str, path: Path, field: str, minimum: int) -> int:
    try:
        v = int(cell.strip())
    except ValueError:
        raise FormatError(path, field, f"expected an integer, got {cell.strip()!r}") from None
    if v < minimum:
        raise FormatError(path, field, f"must be >= {minimum}, got {v}")
    return v


def _csv_float(cell: str, path: Path, field: str) -> float:
    try:
        v = float(cell.strip())
    except ValueError:
        raise FormatError(path, field, f"expected a number, got {cell.strip()!r}") from None
    if not math.isfinite(v):
        raise FormatError(path, field, f"non-finite value {cell.strip()}")
    return v


def _read_results_json(path: Path) -> list[Estimate]:
    data = load_json(path)
    if not isinstance(data, list):
        raise FormatError(path, None, "expected a JSON list of estimates")
    out = []
    for i, d in enumerate(data):
        f = f"[{i}]"
        e = Estimate(
            scene_id=as_int(require(d, "scene_id", path, f), path, f"{f}.scene_id", 0),
            im_id=as_int(require(d, "im_id", path, f), path, f"{f}.im_id", 0),
            obj_id=as_int(require(d, "obj_id", path, f), path, f"{f}.obj_id", 1),
            score=as_float(require(d, "score", path, f), path, f"{f}.score"),
            R=as_array(require(d, "R", path, f), (3, 3), path, f"{f}.R"),
            t=as_array(require(d, "t", path, f), (3,), path, f"{f}.t"),
            time=as_float(d.get("time", -1.0), path, f"{f}.time"),
        )
        out.append(_check_estimate(e, path, f))
    return out


def _num(x: float) -> str:
    return repr(float(x))


def write_results(path: str | Path, estimates: list[Estimate]) -> None:
    """Write estimates as BOP19 CSV or JSON (by suffix), atomically, in the given order.

    Numbers are written with full float64 precision (``repr``), so reading back
    gives the same values bit for bit.

    Args:
        path: the results file (``.json`` for JSON, else CSV).
        estimates: the estimates.

    Raises:
        ValueError: a non-finite R, t, score or time.
    """
    path = Path(path)
    for e in estimates:
        if not (np.all(np.isfinite(e.R)) and np.all(np.isfinite(e.t)) and math.isfinite(e.score)
                and math.isfinite(e.time)):
            raise ValueError(f"{path}: non-finite estimate for scene {e.scene_id} image {e.im_id} obj {e.obj_id}")
    if path.suffix == ".json":
        write_json(path, [
            {"scene_id": int(e.scene_id), "im_id": int(e.im_id), "obj_id": int(e.obj_id),
             "score": float(e.score), "R": np.asarray(e.R, float).reshape(9).tolist(),
             "t": np.asarray(e.t, float).reshape(3).tolist(), "time": float(e.time)}
            for e in estimates
        ])
        return
    lines = [CSV_HEADER]
    for e in estimates:
        R = " ".join(_num(v) for v in np.asarray(e.R, float).reshape(9))
        t = " ".join(_num(v) for v in np.asarray(e.t, float).reshape(3))
        lines.append(f"{int(e.scene_id)},{int(e.im_id)},{int(e.obj_id)},{_num(e.score)},{R},{t},{_num(e.time)}")
    write_text(path, "\n".join(lines) + "\n")


def uncertainty_path(results_path: str | Path) -> Path:
    """The sidecar beside a results file: ``X.csv`` -> ``X.uncertainty.json``."""
    p = Path(results_path)
    return p.with_name(p.stem + ".uncertainty.json")


def write_uncertainty(path: str | Path, results_file: str, records: list[Uncertainty]) -> None:
    """Write the uncertainty sidecar, atomically.

    Args:
        path: the sidecar file.
        results_file: the results file's name, recorded in the sidecar.
        records: one per results row, ``records[i]`` belonging to row i; keypoints
            (3, 14, 2) px (rounded to 1e-4 px on writing).

    Raises:
        ValueError: keypoints of another shape.
    """
    est = []
    for i, u in enumerate(records):
        kp = np.asarray(u.keypoints, float)
        if kp.shape != (3, 14, 2):
            raise ValueError(f"keypoints of record {i} must be (3, 14, 2), got {kp.shape}")
        est.append({
            "row": i, "scene_id": int(u.scene_id), "im_id": int(u.im_id), "obj_id": int(u.obj_id),
            "sigma": np.asarray(u.sigma, float).reshape(3).tolist(),
            "valid_axes": [bool(v) for v in np.asarray(u.valid_axes).reshape(3)],
            "sigma_valid_norm": float(u.sigma_valid_norm) if math.isfinite(u.sigma_valid_norm) else None,
            "keypoints": np.round(kp, 4).tolist(),
            "depth_refined": bool(u.depth_refined),
        })
    write_json(path, {"results": str(results_file), "estimates": est})


def _optional_bool(r: dict, key: str, path: Path, f: str) -> bool:
    v = r.get(key, False)
    if not isinstance(v, bool):
        raise FormatError(path, f"{f}.{key}", f"expected true or false, got {v!r}")
    return v


def read_uncertainty(path: str | Path, estimates: list[Estimate] | None = None) -> list[Uncertainty]:
    """Read the uncertainty sidecar.

    Args:
        path: the sidecar file.
        estimates: the results' estimates; when given, row i must have the same scene,
            image and object ids as estimate i.

    Returns:
        The records in row order (``sigma_valid_norm`` null read as inf).

    Raises:
        FormatError: a malformed field or a row that does not match its estimate.
    """
    path = Path(path)
    d = load_json(path)
    rows = require(d, "estimates", path, "")
    if not isinstance(rows, list):
        raise FormatError(path, "estimates", "expected a list")
    out = []
    for i, r in enumerate(rows):
        f = f"estimates[{i}]"
        if as_int(require(r, "row", path, f), path, f"{f}.row") != i:
            raise FormatError(path, f"{f}.row", f"expected row {i} (rows in results order)")
        valid = require(r, "valid_axes", path, f)
        if not (isinstance(valid, list) and len(valid) == 3 and all(isinstance(v, bool) for v in valid)):
            raise FormatError(path, f"{f}.valid_axes", "expected 3 booleans")
        svn = require(r, "sigma_valid_norm", path, f)
        sigma = as_array(require(r, "sigma", path, f), (3,), path, f"{f}.sigma")
        if np.any(sigma <= 0):
            raise FormatError(path, f"{f}.sigma", "sigmas must be > 0")
        u = Uncertainty(
            scene_id=as_int(require(r, "scene_id", path, f), path, f"{f}.scene_id", 0),
            im_id=as_int(require(r, "im_id", path, f), path, f"{f}.im_id", 0),
            obj_id=as_int(require(r, "obj_id", path, f), path, f"{f}.obj_id", 1),
            sigma=sigma,
            valid_axes=np.array(valid, bool),
            sigma_valid_norm=math.inf if svn is None else as_float(svn, path, f"{f}.sigma_valid_norm"),
            keypoints=as_array(require(r, "keypoints", path, f), (3, 14, 2), path, f"{f}.keypoints"),
            depth_refined=_optional_bool(r, "depth_refined", path, f),
        )
        if estimates is not None:
            if i >= len(estimates):
                raise FormatError(path, f, f"more rows than the {len(estimates)} estimates of the results file")
            e = estimates[i]
            if (e.scene_id, e.im_id, e.obj_id) != (u.scene_id, u.im_id, u.obj_id):
                raise FormatError(path, f, f"ids ({u.scene_id}, {u.im_id}, {u.obj_id}) differ from results row "
                                           f"{i} ({e.scene_id}, {e.im_id}, {e.obj_id})")
        out.append(u)
    if estimates is not None and len(out) != len(estimates):
        raise FormatError(path, "estimates", f"{len(out)} rows for {len(estimates)} estimates")
    return out
