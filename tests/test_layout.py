"""Package boundaries: evaluation stands alone, no import cycles, one CLI per package
(prima6d: the main job over the others)."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("datagen", "model", "slam", "evaluation", "prima6d")


def _imports(pkg: str) -> set[str]:
    """Project packages imported anywhere in ``pkg`` (absolute imports)."""
    found = set()
    for f in (REPO / pkg).rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            found |= {n.split(".")[0] for n in names if n.split(".")[0] in PACKAGES}
    return found - {pkg}


def test_evaluation_imports_no_other_project_package():
    assert _imports("evaluation") == set()


def test_common_plumbing_imports_no_project_package():
    assert _imports("prima6d_common") == set()  # the bottom layer, below evaluation


def test_no_import_cycles_between_packages():
    graph = {p: _imports(p) for p in PACKAGES}

    def reach(start: str, seen: set[str]) -> set[str]:
        for n in graph[start]:
            if n not in seen:
                seen.add(n)
                reach(n, seen)
        return seen

    for p in PACKAGES:
        assert p not in reach(p, set()), f"import cycle through {p}: {graph}"


def test_console_scripts_and_top_level_layout():
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert set(meta["project"]["scripts"]) == {"datagen", "model", "slam", "evaluate", "prima6d"}
    for d in ("datagen", "model", "evaluation", "slam", "prima6d", "tests", "configs", "benchmarks", ".ci"):
        assert (REPO / d).is_dir(), d
