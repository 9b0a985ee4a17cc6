"""Package boundaries: evaluation stands alone, the robot sits below datagen and slam, no
import cycles, shared helpers defined once, one CLI per package (prima6d: the main job
over the others)."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("datagen", "model", "slam", "evaluation", "prima6d", "robot")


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


def test_datagen_does_not_import_slam():
    assert "slam" not in _imports("datagen")  # both use the robot below them


def test_robot_is_below_datagen_and_slam():
    assert _imports("robot") <= {"evaluation"}


#: Helpers and constants every package shares, each defined at module level in one module.
DEFINED_ONCE = {
    "make_T": "evaluation/geometry/transforms.py",
    "inv_T": "evaluation/geometry/transforms.py",
    "look_at": "evaluation/geometry/transforms.py",
    "rotation_angle": "evaluation/geometry/transforms.py",
    "axis_angle_to_matrix": "evaluation/geometry/transforms.py",
    "N_KEYPOINTS": "evaluation/geometry/primitive.py",
    "SIGMA_O": "evaluation/geometry/primitive.py",
    "hand_eye": "robot/scan.py",
    "plan_scan": "robot/scan.py",
    "SIGMA_ICP": "evaluation/geometry/primitive.py",
    "DETECTIONS": "model/config.py",
    "parse_obj_ids": "prima6d_common/cli.py",
    "parse_sets": "prima6d_common/cli.py",
    "renamed": "prima6d_common/cli.py",
}


def test_shared_helpers_and_constants_are_defined_once():
    found: dict[str, list[str]] = {n: [] for n in DEFINED_ONCE}
    for pkg in (*PACKAGES, "prima6d_common", "benchmarks"):
        for f in sorted((REPO / pkg).rglob("*.py")):
            rel = f.relative_to(REPO).as_posix()
            for node in ast.walk(ast.parse(f.read_text(), str(f))):
                if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                    names = [node.name]
                elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                    names = [t.id for t in targets if isinstance(t, ast.Name)]
                else:
                    continue
                for n in names:
                    if n in found:
                        found[n].append(rel)
    assert found == {n: [m] for n, m in DEFINED_ONCE.items()}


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
    for d in ("datagen", "model", "evaluation", "slam", "robot", "prima6d", "tests", "configs",
              "benchmarks", ".ci"):
        assert (REPO / d).is_dir(), d
