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

_PROG = "prima6d"  # the running tool's name, for its messages (set by run)


def run(app: Callable[..., object], prog: str, extra: tuple[type[BaseException], ...] = ()) -> None:
    """Run a Typer/Click app; a user error (USER_ERRORS or ``extra``) prints
    ``prog: error: MESSAGE`` and exits 2."""
    global _PROG
    _PROG = prog
    try:
        app(prog_name=prog, standalone_mode=True)
    except USER_ERRORS + extra as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        print(f"{prog}: error: {msg}", file=sys.stderr)
        sys.exit(2)


# --------------------------------------------------------------------------- one vocabulary
# Every command spells the same thing the same way: --dataset (a BOP dataset folder), --out
# (an output folder or file), --run (a run folder of weights), --obj-ids 10,5 (repeated or
# comma list), --objects builtin|lmo|tless|PATH (an object set), --n-objects N (a count),
# --set KEY=VALUE (a config override). Old spellings are hidden options that still work for
# one release (0.1.x) and print one deprecation line.

#: The release after which the old spellings are removed.
REMOVED_IN = "0.2"


class OptionError(UserError):
    """A wrong command-line option: one line ``PROG: error: OPTION: message``, exit 2.

    Args:
        option: the option's name, e.g. ``--obj-ids``.
        message: what is wrong with it.
    """

    def __init__(self, option: str, message: str) -> None:
        super().__init__(f"{option}: {message}")
        self.option = option




def renamed(new_value: object, old_value: object, new: str, old: str, *, required: bool = False) -> object:
    """The value of an option given under its new name ``new`` or its deprecated name ``old``.

    Args:
        new_value: the value of ``new`` (None when not given).
        old_value: the value of the hidden ``old`` option (None when not given).
        new: the option's name, e.g. ``--dataset``.
        old: its deprecated name, e.g. ``--data``.
        required: a missing value is a usage error (exit 2) naming ``new``.

    Returns:
        ``old_value`` when the old spelling was used (after one deprecation line on
        stderr), else ``new_value``.

    Raises:
        OptionError: both spellings were given, or neither while ``required``.
    """
    if old_value is not None and old_value != []:
        if new_value is not None and new_value != []:
            raise OptionError(new, f"given as both {new} and {old}; {old} is the old name of {new}")
        print(f"{_PROG}: warning: {old} is deprecated and will be removed in {REMOVED_IN}; use {new}",
              file=sys.stderr)
        return old_value
    if required and (new_value is None or new_value == []):
        raise OptionError(new, "missing (a required option)")
    return new_value


def parse_obj_ids(items: list[str] | str | None, option: str = "--obj-ids") -> list[int] | None:
    """Object ids of ``--obj-ids``: repeated, comma-separated, or both.

    Args:
        items: the option's values, e.g. ``["10,5"]``, ``["10", "5"]`` or ``"10,5"``;
            None, empty or ``all`` for every object.
        option: the option's name in error messages.

    Returns:
        The ids in the order given, duplicates dropped; None for every object.

    Raises:
        OptionError: an item is not a positive integer.
    """
    if items is None:
        return None
    parts = [p.strip() for item in ([items] if isinstance(items, str) else items) for p in item.split(",")]
    parts = [p for p in parts if p]
    if not parts or parts == ["all"]:
        return None
    ids: list[int] = []
    for p in parts:
        if not (p.isascii() and p.isdigit()) or int(p) < 1:
            raise OptionError(option, f"{p!r} is not an object id (expected ids >= 1, e.g. 10,5)")
        if int(p) not in ids:
            ids.append(int(p))
    return ids


def parse_sets(items: list[str] | None) -> dict[str, object]:
    """Config overrides of ``--set KEY=VALUE`` (repeatable).

    Args:
        items: ``KEY=VALUE`` strings: dotted keys of the command's config, YAML values
            (``train.epochs=3``, ``render.spp=16``, ``objects=[10,5]``).

    Returns:
        ``{dotted key: value}``, for the configs' ``load_config(path, **overrides)``.

    Raises:
        OptionError: an item without ``=`` or with an empty key, or an invalid YAML value.
    """
    import yaml

    out: dict[str, object] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise OptionError("--set", f"{item!r}: expected KEY=VALUE, e.g. train.epochs=2")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise OptionError("--set", f"{item!r}: the value is not valid YAML") from None
    return out
