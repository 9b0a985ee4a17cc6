"""Shared fixtures: the real LM-O sample in ../shared and the shipped built-in set."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LMO_DEV = REPO.parent / "shared" / "datasets" / "lmo-dev"


@pytest.fixture(scope="session")
def lmo_dev() -> Path:
    """The real LM-O sample (8 models, 20 test images of scene 2)."""
    if not (LMO_DEV / "models" / "models_info.json").is_file():
        pytest.fail(f"the LM-O sample is missing at {LMO_DEV} (CI and sessions have ../shared)")
    return LMO_DEV


@pytest.fixture(scope="session")
def builtin_set():
    """The built-in ObjectSet (the committed BOP files)."""
    from datagen.objects import sets

    return sets.resolve("builtin")
