"""YAML configs validated by pydantic, shared by every package of the project.

A config is a tree of :class:`StrictConfig` sections (unknown keys are errors, values are
frozen). :func:`load_yaml` reads a file, applies dotted command-line overrides and fails
with one line naming the file and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import UserError

__all__ = ["ConfigError", "StrictConfig", "load_yaml"]


class ConfigError(UserError, ValueError):
    """An invalid config file or override: the message names the file and the field."""


class StrictConfig(BaseModel):
    """A config section: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


M = TypeVar("M", bound=BaseModel)


def load_yaml(cls: type[M], path: str | Path | None, **overrides: object) -> M:
    """Read a YAML file (None = defaults) into the pydantic model ``cls``, after applying
    dotted overrides (``{"train.epochs": 3}``; None values are skipped).
    Errors: ConfigError naming the file and the field."""
    data: dict = {}
    where = str(path) if path else "config"
    if path is not None:
        p = Path(path)
        try:
            data = yaml.safe_load(p.read_text()) or {}
        except FileNotFoundError:
            raise ConfigError(f"{p}: config file not found") from None
        except yaml.YAMLError as e:
            raise ConfigError(f"{p}: malformed YAML ({str(e).splitlines()[0]})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{p}: expected a mapping at the top level")
    for key, value in overrides.items():
        if value is None:
            continue
        node = data
        parts = key.split(".")
        for k in parts[:-1]:
            nxt = node.setdefault(k, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"{where}: field '{k}': expected a mapping")
            node = nxt
        node[parts[-1]] = value
    try:
        return cls.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        field = ".".join(str(x) for x in err["loc"]) or "config"
        raise ConfigError(f"{where}: field '{field}': {err['msg']}") from None
