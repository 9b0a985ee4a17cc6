"""Validation helpers shared by all BOP readers.

Every reader turns bad input into a :class:`FormatError` whose one-line message
names the file and the field, e.g.
``scene_gt.json: field '3[0].cam_R_m2c': not a rotation (|R^T R - I| = 0.2 > 0.02)``.
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from prima6d_common.errors import UserError

#: Max. absolute entry of R^T R - I accepted for a rotation matrix. Real BOP ground
#: truth is not exactly orthonormal (LM-O scene 2 reaches 9.4e-3, from its original
#: annotation); 2e-2 accepts it and still rejects scaled (1.02 x R and beyond),
#: sheared or garbage matrices.
ROTATION_TOL = 2e-2


class FormatError(UserError, ValueError):
    """Bad content in a BOP file: the message names the file and the field."""

    def __init__(self, path: str | Path, field: str | None, problem: str) -> None:
        self.path = Path(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}: field '{field}'" if field else f"{self.path}"
        super().__init__(f"{where}: {problem}")


def load_json(path: str | Path) -> Any:
    """Parse a JSON file (gzip-compressed when its name ends in ``.gz``).

    Raises:
        FormatError: a missing, unreadable or malformed file.
    """
    path = Path(path)
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8") as f:
                text = f.read()
        else:
            text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError(path, None, "file not found") from None
    except (EOFError, UnicodeDecodeError, gzip.BadGzipFile) as e:
        raise FormatError(path, None, f"cannot read gzip ({e})") from None
    except OSError as e:
        raise FormatError(path, None, f"cannot read ({e.strerror})") from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise FormatError(path, None, f"malformed JSON at line {e.lineno} col {e.colno}: {e.msg}") from None
    except _NonFinite as e:
        raise FormatError(path, None, f"non-finite number {e} (JSON allows only finite numbers)") from None


class _NonFinite(ValueError):
    pass


def _reject_constant(name: str) -> float:
    raise _NonFinite(name)


def require(obj: Any, key: str, path: Path, field: str) -> Any:
    """``obj[key]`` of a parsed JSON object.

    Args:
        obj: the parsed object.
        key: the key.
        path: the file, for the message.
        field: the object's field path, for the message.

    Raises:
        FormatError: a missing key or a non-object.
    """
    if not isinstance(obj, dict):
        raise FormatError(path, field, f"expected a JSON object, got {type(obj).__name__}")
    if key not in obj:
        raise FormatError(path, _join(field, key), "missing")
    return obj[key]


def _join(field: str, key: str) -> str:
    return f"{field}.{key}" if field else key


def as_int(value: Any, path: Path, field: str, minimum: int | None = None) -> int:
    """An integer (JSON ints, or integral floats such as 3.0).

    Args:
        value: the parsed value.
        path: the file, for the message.
        field: the field path, for the message.
        minimum: the least value allowed, or None.

    Raises:
        FormatError: not an integer, or below ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FormatError(path, field, f"expected an integer, got {value!r}")
    if isinstance(value, float) and (not math.isfinite(value) or value != int(value)):
        raise FormatError(path, field, f"expected an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise FormatError(path, field, f"must be >= {minimum}, got {value}")
    return value


def as_float(value: Any, path: Path, field: str, positive: bool = False) -> float:
    """A finite float.

    Args:
        value: the parsed value.
        path: the file, for the message.
        field: the field path, for the message.
        positive: require > 0.

    Raises:
        FormatError: not a finite number, or not > 0 with ``positive``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FormatError(path, field, f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise FormatError(path, field, f"non-finite value {value}")
    if positive and value <= 0:
        raise FormatError(path, field, f"must be > 0, got {value}")
    return value


def as_array(value: Any, shape: tuple[int, ...], path: Path, field: str) -> np.ndarray:
    """A finite float64 array of ``shape``; a flat list of the right length is reshaped.

    Row-major order, as BOP stores ``cam_K`` and ``cam_R_m2c``.

    Raises:
        FormatError: not numbers, non-finite, or another size.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FormatError(path, field, f"expected {_shape_str(shape)} numbers") from None
    if arr.size != math.prod(shape) or (arr.ndim != 1 and arr.shape != shape):
        raise FormatError(path, field, f"expected {_shape_str(shape)} numbers, got shape {arr.shape}")
    arr = arr.reshape(shape)
    if not np.isfinite(arr).all():
        raise FormatError(path, field, "contains NaN or infinity")
    return arr


def _shape_str(shape: tuple[int, ...]) -> str:
    return "x".join(str(s) for s in shape) if len(shape) > 1 else str(shape[0])


def check_rotation(R: np.ndarray, path: Path, field: str, tol: float = ROTATION_TOL) -> np.ndarray:
    """Check that the 3x3 ``R`` is a proper rotation: |R^T R - I|_max <= tol, det(R) > 0.

    In plain floats (every results row and GT instance passes here; numpy's small-matrix
    calls cost more than the arithmetic).

    Returns:
        ``R`` itself.

    Raises:
        FormatError: not a proper rotation within ``tol``.
    """
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(R, np.float64).tolist()
    # R^T R: the dot products of the columns (a, d, g), (b, e, h), (c, f, i)
    dev = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0), abs(c * c + f * f + i * i - 1.0),
              abs(a * b + d * e + g * h), abs(a * c + d * f + g * i), abs(b * c + e * f + h * i))
    if dev > tol:
        raise FormatError(path, field, f"not a rotation matrix (max |R^T R - I| = {dev:.3g} > {tol:g})")
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0:
        raise FormatError(path, field, "not a rotation matrix (det(R) < 0, a reflection)")
    return R


def as_rotation(value: Any, path: Path, field: str) -> np.ndarray:
    """A row-major 3x3 rotation matrix, checked with :func:`check_rotation`."""
    return check_rotation(as_array(value, (3, 3), path, field), path, field)


def int_key(key: str, path: Path, field: str = "") -> int:
    """A JSON object key that must be a non-negative integer id (image or object id)."""
    if not key.isdigit():
        raise FormatError(path, _join(field, key) if field else key, "key is not an integer id")
    return int(key)
