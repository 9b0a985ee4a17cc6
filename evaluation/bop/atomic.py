"""Writers never leave a half-written file: write to a temporary name, then rename."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from prima6d_common.tmpfiles import tmp_name


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``.

    The temporary name keeps the suffix so that image writers pick the format from it.
    On an exception (or a killed process) ``path`` is untouched. The parent folder is
    created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(tmp_name(path.stem, path.suffix))  # a dead run's: prima6d_common.tmpfiles.clean_stale
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` atomically (UTF-8, fsynced).

    Args:
        path: the file.
        text: its content.
    """
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` atomically (fsynced).

    Args:
        path: the file.
        data: its content.
    """
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def dumps_bop(content: Any) -> str:
    """JSON in bop_toolkit's layout: one top-level key (sorted, ints numerically) or
    list element per line, inner objects with sorted keys. Any JSON reader reads it.

    Raises:
        ValueError: NaN or inf in ``content``.
    """
    if isinstance(content, dict):
        items = sorted(content.items(), key=lambda kv: _sort_key(kv[0]))
        lines = [f"  {json.dumps(str(k))}: {json.dumps(v, sort_keys=True, allow_nan=False)}" for k, v in items]
        return "{\n" + ",\n".join(lines) + ("\n}" if lines else "}")
    if isinstance(content, list):
        lines = [f"  {json.dumps(v, sort_keys=True, allow_nan=False)}" for v in content]
        return "[\n" + ",\n".join(lines) + ("\n]" if lines else "]")
    return json.dumps(content, sort_keys=True, allow_nan=False)


def _sort_key(k: Any) -> tuple[int, Any]:
    if isinstance(k, int) or (isinstance(k, str) and k.isdigit()):
        return (0, int(k))
    return (1, str(k))


def write_json(path: str | Path, content: Any) -> None:
    """Write ``content`` as BOP-style JSON (:func:`dumps_bop`), atomically.

    Args:
        path: the file.
        content: JSON-serializable content.

    Raises:
        ValueError: NaN or inf in ``content``.
    """
    write_text(path, dumps_bop(content))
