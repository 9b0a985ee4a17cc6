"""The base of the errors that are the user's input (or a refused budget), not a bug."""

from __future__ import annotations


class UserError(Exception):
    """An error a command-line tool reports as one line (``PROG: error: MESSAGE``, exit 2)."""
