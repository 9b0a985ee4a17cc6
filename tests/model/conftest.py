"""A tiny rendered training set shared by the model tests (datagen run as a user would)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.cli import run

REPO = Path(__file__).resolve().parents[2]
#: the asymmetric l_bracket and the 6-fold symmetric hex_nut
OBJ_IDS = (10, 5)


@pytest.fixture(scope="session")
def crop_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 scenes x 3 images of 256 x 192 px with objects 10 and 5 (split train_pbr)."""
    out = tmp_path_factory.mktemp("model-data") / "ds"
    ids = [a for o in OBJ_IDS for a in ("--obj-ids", str(o))]
    r = run("datagen", "render", "--objects", "builtin", *ids, "--dataset", out,
            "--config", REPO / "configs" / "datagen" / "tiny.yaml", "--scenes", "2", "--images-per-scene", "3",
            "--width", "256", "--height", "192", "--seed", "5")
    assert r.returncode == 0, r.stderr
    return out
