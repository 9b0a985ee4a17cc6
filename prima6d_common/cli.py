"""Shared behaviour of the project's command-line tools.

Expected failures (bad input files, missing datasets, unknown ids) end with one line
on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from .errors import UserError

#: Exceptions that are the user's input, not a bug (evaluation's FormatError, ConfigError and
#: BudgetError are UserErrors; a missing dataset is a FileNotFoundError).
USER_ERRORS: tuple[type[BaseException], ...] = (UserError, KeyError, FileNotFoundError, FileExistsError)


def run(app: Callable[..., object], prog: str, extra: tuple[type[BaseException], ...] = ()) -> None:
    """Run a Typer/Click app; a user error (USER_ERRORS or ``extra``) prints
    ``prog: error: MESSAGE`` and exits 2."""
    try:
        app(prog_name=prog, standalone_mode=True)
    except USER_ERRORS + extra as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        print(f"{prog}: error: {msg}", file=sys.stderr)
        sys.exit(2)
