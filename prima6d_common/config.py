"""YAML configs validated by pydantic, shared by every package of the project.

A config is a tree of :class:`StrictConfig` sections (unknown keys are errors, values are
frozen). :func:`load_yaml` reads a file (duplicate keys are errors, not silent
overrides), applies dotted command-line overrides and fails with one line naming the
file and the field.
"""

from __future__ import annotations

import types
import typing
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


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys (a silent override otherwise)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: str | Path) -> dict:
    """The top-level mapping of a YAML file ({} when empty). Errors: ConfigError naming the
    file (and the line and column of a syntax error or a duplicate key)."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{p}: config file not found") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(f"{p}: malformed YAML{where}: {' '.join(str(problem).split())}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def validate(cls: type[M], data: dict, where: str) -> M:
    """``cls.model_validate(data)``; every error in one line: ``WHERE: field 'a.b': message; ...``."""
    try:
        return cls.model_validate(data)
    except ValidationError as e:
        # the members of a union field fail one by one: one clause per field, "... or ..."
        fields: dict[tuple, list[dict]] = {}
        for err in e.errors():
            fields.setdefault(_field_loc(cls, tuple(err["loc"])), []).append(err)
        msgs = [f"field '{'.'.join(str(x) for x in loc) or 'config'}': "
                + " or ".join(dict.fromkeys(" ".join(err["msg"].removeprefix("Value error, ").split())
                                            for err in errs)) + _given(errs[0]) for loc, errs in fields.items()]
        raise ConfigError(f"{where}: " + "; ".join(msgs)) from None


def _field_loc(cls: type[BaseModel], loc: tuple) -> tuple:
    """``loc`` of a pydantic error without the union member's tag that pydantic appends
    after a union field (``('render', 'denoise', 'bool')`` -> ``('render', 'denoise')``)."""
    model: object = cls
    for i, x in enumerate(loc):
        if not (isinstance(model, type) and issubclass(model, BaseModel) and x in model.model_fields):
            break
        ann = model.model_fields[x].annotation
        if typing.get_origin(ann) in (typing.Union, types.UnionType) and len(loc) == i + 2 \
                and isinstance(loc[i + 1], str):
            return loc[: i + 1]
        model = ann
    return loc


def _given(err: dict) -> str:
    """`` (got VALUE)`` for an error about a scalar the user wrote (a misspelt choice, say)."""
    v = err.get("input")
    if err.get("type") in ("missing", "extra_forbidden") or not isinstance(v, str | int | float | bool):
        return ""
    text = repr(v)
    return f" (got {text})" if len(text) <= 60 else ""


def load_yaml(cls: type[M], path: str | Path | None, **overrides: object) -> M:
    """Read a YAML file (None = defaults) into the pydantic model ``cls``, after applying
    dotted overrides (``{"train.epochs": 3}``; None values are skipped).
    Errors: ConfigError naming the file and the field."""
    data: dict = read_yaml(path) if path is not None else {}
    where = str(path) if path else "config"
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
    return validate(cls, data, where)
