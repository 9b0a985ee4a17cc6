"""Steps whose cost grows with their input run under a budget, so that no input can take
the machine down: an estimate checked before the work (:func:`check_budget`) and a child
process with a memory limit (:func:`run_limited`), whose death becomes one line.

The limit is ``PRIMA6D_MEM_LIMIT_MB`` (default :data:`DEFAULT_MEM_LIMIT_MB`) of address
space for the child (``RLIMIT_AS``), which includes its libraries (~0.3 GB for pymeshlab).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Callable
from typing import Any

from .errors import UserError

DEFAULT_MEM_LIMIT_MB = 6144
ENV_MEM_LIMIT = "PRIMA6D_MEM_LIMIT_MB"


class BudgetError(UserError, RuntimeError):
    """A step refused or stopped for exceeding its budget; the message is one line."""


def mem_limit_mb() -> int:
    """The memory limit in MB of a limited step (``$PRIMA6D_MEM_LIMIT_MB`` or the default)."""
    raw = os.environ.get(ENV_MEM_LIMIT)
    if raw is None:
        return DEFAULT_MEM_LIMIT_MB
    try:
        v = int(raw)
    except ValueError:
        raise BudgetError(f"{ENV_MEM_LIMIT}={raw!r}: not an integer number of MB") from None
    if v <= 0:
        raise BudgetError(f"{ENV_MEM_LIMIT}={raw!r}: must be > 0 MB")
    return v


def check_budget(what: str, estimate_mb: float, detail: str, limit_mb: int | None = None) -> None:
    """Refuse (BudgetError) when a step's estimated memory exceeds the limit.

    what: the step and its input ("square_socket: uniform resampling"); detail: how the
    estimate was made ("grid 4000 x 4000 x 400 cells of 0.25 mm").
    """
    limit = mem_limit_mb() if limit_mb is None else limit_mb
    if estimate_mb > limit:
        raise BudgetError(f"{what}: needs about {estimate_mb:,.0f} MB ({detail}), over the "
                          f"{limit:,} MB limit (set {ENV_MEM_LIMIT} to allow more)")


def _child_main() -> None:
    """The child of :func:`run_limited`: limit, then run the pickled call read from stdin
    and write the pickled outcome to the original stdout (library output goes to stderr)."""
    import pickle
    import resource

    limit_bytes = int(sys.argv[1])
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))
    try:
        fn, args, kwargs = pickle.load(sys.stdin.buffer)
        result: tuple = ("ok", fn(*args, **kwargs))
    except MemoryError:
        result = ("mem", "")
    except BaseException as e:  # noqa: BLE001  (reported to the parent as one line)
        text = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        result = ("mem", "") if "bad_alloc" in text else ("err", text.splitlines()[0])
    try:
        data = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
    except MemoryError:
        data = pickle.dumps(("mem", ""))
    out.write(data)
    out.close()


def run_limited(fn: Callable[..., Any], *args: Any, what: str, limit_mb: int | None = None,
                **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` in a fresh Python process limited to ``limit_mb`` MB of
    address space (``RLIMIT_AS``); its result is returned (pickled back).

    A child that runs out of memory (MemoryError, std::bad_alloc) or dies (a signal, e.g.
    the kernel's OOM killer or a crash in a C++ library) raises BudgetError with one line
    naming ``what``; another exception in the child raises BudgetError with its message.
    ``fn`` must be importable (a module-level function); the child imports only its module.
    """
    import pickle

    limit = mem_limit_mb() if limit_mb is None else limit_mb
    payload = pickle.dumps((fn, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
    proc = subprocess.run([sys.executable, "-c", "from prima6d_common.limits import _child_main; _child_main()",
                           str(limit * 2**20)], input=payload, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        status, value = pickle.loads(proc.stdout) if proc.stdout else ("died", "")
    except Exception:  # noqa: BLE001  (a truncated answer: the child died while writing)
        status, value = "died", ""
    if status == "ok":
        return value
    if status == "mem":
        raise BudgetError(f"{what}: ran out of its {limit:,} MB memory limit (set {ENV_MEM_LIMIT} to allow more)")
    if status == "died":
        code = proc.returncode
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        last = proc.stderr.decode("utf-8", "replace").strip().splitlines()[-1:] if proc.stderr else []
        raise BudgetError(f"{what}: the child process died ({how}) under its {limit:,} MB memory limit"
                          + (f": {last[0][:200]}" if last and code >= 0 else "") + f" (set {ENV_MEM_LIMIT} to allow more)")
    raise BudgetError(f"{what}: {value}")
