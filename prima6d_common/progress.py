"""Progress display for the command-line tools: rich bars on a terminal, plain lines in a log.

When stdout is not a terminal (``make demo | tee log``, CI, a subprocess with captured
output) a rich bar prints nothing until it ends, so a log shows nothing for minutes.
:func:`progress` then returns :class:`LogProgress` instead, with the part of rich's
``Progress`` API the tools use (``add_task``, ``update``, ``advance``, context manager),
which prints one line per task each time it crosses another 10 % of its total, at least
every 30 s while it runs, and once at the end::

    images 40/200 (20%) 2.3/s elapsed 0:00:17 eta 0:01:09 | 2.31 img/s
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, Any

#: ``callback(task, done, total, metrics)``: how long-running library functions report
#: progress to a CLI (``model train``'s epochs, sigma fit and calibration).
ProgressCallback = Callable[[str, int, int, dict[str, float]], None]

#: Seconds between two lines of a running task at most, and the fraction step.
LOG_INTERVAL_S = 30.0
LOG_STEP = 0.1


def _hms(s: float) -> str:
    s = round(s)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


@dataclass
class _Task:
    name: str
    total: float | None
    completed: float = 0.0
    description: str = ""
    fields: dict[str, Any] = field(default_factory=dict)
    start: float = 0.0
    last_line: float = 0.0
    last_step: int = 0  # number of LOG_STEP fractions already reported
    finished: bool = False


class LogProgress:
    """Plain-line progress (see the module docstring).

    Args:
        name: label of the tasks that have no ``name`` field.
        stream: where the lines go; None for ``sys.stdout`` at the time of each line.
        interval_s: the longest time between two lines of a running task, s.
        step: fraction of the total between two lines.
        clock: time source in s (injectable for tests).
    """

    def __init__(self, name: str = "progress", stream: IO[str] | None = None,
                 interval_s: float = LOG_INTERVAL_S, step: float = LOG_STEP,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.name, self.stream, self.interval_s, self.step, self.clock = name, stream, interval_s, step, clock
        self.tasks: dict[int, _Task] = {}

    def __enter__(self) -> LogProgress:  # noqa: PYI034
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            for t in self.tasks.values():
                if not t.finished and (t.completed > 0 or t.total):
                    self._line(t)

    def add_task(self, description: str = "", total: float | None = None, **fields: Any) -> int:
        """Add a task (rich's ``add_task``).

        Args:
            description: shown after the counts when ``fields`` has a ``name``; dropped
                otherwise (rich shows it in a column).
            total: the count at completion; None when unknown (no percentages, eta or
                per-step lines).
            **fields: rich task fields; ``name``, else the progress' name, labels the task.

        Returns:
            The task id.
        """
        now = self.clock()
        label = str(fields.get("name") or self.name)
        tid = len(self.tasks)
        self.tasks[tid] = _Task(label, total, description=description if fields.get("name") else "",
                                fields=dict(fields), start=now, last_line=now)
        return tid

    def advance(self, task_id: int, advance: float = 1) -> None:
        """Add ``advance`` to the completed count of task ``task_id`` (see :meth:`update`)."""
        self.update(task_id, advance=advance)

    def update(self, task_id: int, *, total: float | None = None, completed: float | None = None,
               advance: float | None = None, description: str | None = None, **fields: Any) -> None:
        """Update a task (rich's ``update``) and print a line when it completes, crosses
        another ``step`` of its total, or has printed nothing for ``interval_s``.

        Args:
            task_id: the id from :meth:`add_task`.
            total: new total, or None to keep it.
            completed: new completed count, or None to keep it.
            advance: amount added to the completed count, or None.
            description: new description, or None to keep it.
            **fields: task fields to update.
        """
        t = self.tasks[task_id]
        if total is not None:
            t.total = total
        if completed is not None:
            t.completed = completed
        if advance is not None:
            t.completed += advance
        if description is not None:
            t.description = description
        t.fields.update(fields)
        now = self.clock()
        if t.total:
            frac = t.completed / t.total
            step = int(frac / self.step + 1e-9)
            if frac >= 1.0 and not t.finished:
                t.finished = True
                self._line(t)
                return
            if step > t.last_step:
                t.last_step = step
                self._line(t)
                return
        if now - t.last_line >= self.interval_s:
            self._line(t)

    def _line(self, t: _Task) -> None:
        now = self.clock()
        t.last_line = now
        el = now - t.start
        done = f"{t.completed:g}" + (f"/{t.total:g} ({100 * t.completed / t.total:.0f}%)" if t.total else "")
        parts = [t.name, done]
        if el > 0 and t.completed > 0:
            parts.append(f"{t.completed / el:.3g}/s")
        parts.append(f"elapsed {_hms(el)}")
        if t.total and 0 < t.completed < t.total and el > 0:
            parts.append(f"eta {_hms(el * (t.total - t.completed) / t.completed)}")
        line = " ".join(parts) + (f" | {t.description}" if t.description else "")
        stream = self.stream or sys.stdout
        print(line, file=stream, flush=True)


def progress(*columns: Any, name: str = "progress", disable: bool = False, **kwargs: Any) -> Any:
    """A progress display suited to stdout.

    Args:
        *columns: rich columns (rich only).
        name: label of a :class:`LogProgress`'s tasks.
        disable: show nothing (a disabled rich ``Progress``).
        **kwargs: further rich ``Progress`` arguments (rich only).

    Returns:
        A rich ``Progress(*columns, **kwargs)`` when stdout is a terminal or ``disable``,
        else a :class:`LogProgress` labelled ``name``.
    """
    from rich.console import Console
    from rich.progress import Progress

    if disable or Console().is_terminal:
        return Progress(*columns, disable=disable, **kwargs)
    return LogProgress(name)
