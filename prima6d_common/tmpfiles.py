"""Temporary files and folders named after their writer's process id, and the removal of
those left by processes that died (SIGKILL, out of memory) before they could clean up.

Writers name temporaries ``.NAME.tmpPID`` or ``.NAME.tmpPID.SUFFIX`` (see
``evaluation.bop.atomic_path``); :func:`clean_stale` removes those whose PID is no longer
a running process on this machine, and leaves those of live processes alone.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

_TMP = re.compile(r"^\..+\.tmp(\d+)(\.[^.]+)?$")


def tmp_name(name: str, suffix: str = "") -> str:
    """The temporary name of ``name`` for this process.

    Args:
        name: the final file or folder name.
        suffix: appended after the PID, e.g. ``.png`` (with its dot).

    Returns:
        ``.NAME.tmpPID[SUFFIX]`` (a name, not a path).
    """
    return f".{name}.tmp{os.getpid()}{suffix}"


def writer_pid(path: str | Path) -> int | None:
    """The PID in a temporary's name, None when ``path`` is not named as one."""
    m = _TMP.match(Path(path).name)
    return int(m.group(1)) if m else None


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this machine (ours or another user's)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(folder: str | Path, recursive: bool = False) -> list[Path]:
    """Remove the temporaries of dead processes in ``folder``.

    Args:
        folder: the folder to clean; a missing folder is no error.
        recursive: also clean the subfolders (not those inside removed temporaries).

    Returns:
        The removed files and folders.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    stack = [folder]
    while stack:
        d = stack.pop()
        try:
            entries = list(os.scandir(d))
        except OSError:
            continue
        for e in entries:
            pid = writer_pid(e.name)
            if pid is not None and not pid_alive(pid):
                p = Path(e.path)
                if e.is_dir(follow_symlinks=False):
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
                removed.append(p)
            elif recursive and e.is_dir(follow_symlinks=False):
                stack.append(Path(e.path))
    return removed
