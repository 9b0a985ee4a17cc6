"""The shared strict YAML loader: one line naming the file, the field (and the line)."""

from __future__ import annotations

from typing import Literal

import pytest
from pydantic import Field

from prima6d_common.config import ConfigError, StrictConfig, load_yaml


class Train(StrictConfig):
    epochs: int = Field(10, ge=1)
    lr: float = Field(1e-3, gt=0)


class Cfg(StrictConfig):
    train: Train = Train()
    name: str = "x"


def _load(tmp_path, text: str, **overrides):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p, lambda: load_yaml(Cfg, p, **overrides)


def test_values_defaults_and_overrides(tmp_path):
    p, load = _load(tmp_path, "train: {epochs: 3}\n", **{"train.lr": 0.5, "name": None})
    c = load()
    assert (c.train.epochs, c.train.lr, c.name) == (3, 0.5, "x")
    assert load_yaml(Cfg, None) == Cfg()
    assert load_yaml(Cfg, _load(tmp_path, "")[0]) == Cfg()  # an empty file: the defaults


@pytest.mark.parametrize("text, message", [
    ("train: {epochs: 0, lr: -1}\n", "c.yaml: field 'train.epochs': Input should be greater than or equal to 1 "
                                     "(got 0); field 'train.lr': Input should be greater than 0 (got -1)"),
    ("train: {epochs: 3}\ntrain: {epochs: 4}\n", "c.yaml: malformed YAML at line 2, column 1: duplicate key 'train'"),
    ("train: {epochs: 3\n", "c.yaml: malformed YAML at line 2, column 1:"),
    ("- train\n", "c.yaml: expected a mapping at the top level, got list"),
    ("trian: {}\n", "c.yaml: field 'trian': Extra inputs are not permitted"),
])
def test_errors_are_one_line_naming_file_and_field(tmp_path, text, message):
    p, load = _load(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load()
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(p.parent)) and message in msg


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no.yaml: config file not found"):
        load_yaml(Cfg, tmp_path / "no.yaml")


class Choice(StrictConfig):
    mode: bool | Literal["auto"] = True
    weight: float | None = Field(None, ge=0)


def test_a_union_field_is_one_clause(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("mode: maybe\nweight: -1\n")
    with pytest.raises(ConfigError) as e:
        load_yaml(Choice, p)
    msg = str(e.value)
    # one clause per field: the union's two members joined, then the optional float's bound
    assert msg.count("field '") == 2 and "field 'mode':" in msg and "field 'weight':" in msg, msg
    assert "'mode.bool'" not in msg and "boolean" in msg and "'auto'" in msg and "(got 'maybe')" in msg, msg
    assert "\n" not in msg
