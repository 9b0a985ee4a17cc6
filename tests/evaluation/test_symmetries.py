"""evaluation.symmetries and ``evaluate symmetries``: automatic symmetry annotation.

The expected symmetries never come from the code under test: synthetic meshes have the
groups of their construction (C_n, D_n, the cube's O, a cylinder's continuous axis plus
half-turns, a cone's axis only, none), the built-in parts the exact annotations datagen
builds them with, and the LM-O scans the symmetries BOP lists in their models_info.json.
Sets of transforms are compared up to 0.5 mm (max. displacement of the model's points).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from evaluation import bop
from evaluation import symmetries as sym
from evaluation.geometry.symmetry import symmetry_transforms

TOL_MM = 0.5
BIN = Path(sys.executable).parent


# --- meshes with known groups -------------------------------------------------------------------

def _frustum(profile: np.ndarray, height: float, top_scale: float) -> trimesh.Trimesh:
    """Closed solid between a star-shaped polygon (k, 2) (mm) at z = -h/2 and the same polygon
    scaled by top_scale at z = +h/2; the caps are fans from the z axis."""
    k = len(profile)
    V = np.concatenate([np.c_[profile, np.full(k, -height / 2)], np.c_[profile * top_scale, np.full(k, height / 2)],
                        [[0.0, 0.0, -height / 2], [0.0, 0.0, height / 2]]])
    F = []
    for i in range(k):
        j = (i + 1) % k
        F += [[i, j, k + j], [i, k + j, k + i], [2 * k, j, i], [2 * k + 1, k + i, k + j]]
    return trimesh.Trimesh(V, np.array(F), process=False)


def _regular_polygon(n: int, r: float) -> np.ndarray:
    a = 2 * np.pi * np.arange(n) / n
    return r * np.c_[np.cos(a), np.sin(a)]


def _chiral_star(n: int, r_out: float, r_in: float) -> np.ndarray:
    """Sawtooth outline: tips at 2 pi k / n, notches 30 % of the way to the next tip (not
    halfway), so no mirror line: the extruded frustum has C_n only."""
    out = []
    for k in range(n):
        a, b = 2 * np.pi * k / n, 2 * np.pi * (k + 0.3) / n
        out += [[r_out * np.cos(a), r_out * np.sin(a)], [r_in * np.cos(b), r_in * np.sin(b)]]
    return np.array(out)


def _T(axis: tuple[float, float, float], deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.deg2rad(deg) * np.asarray(axis, float) / np.linalg.norm(axis)).as_matrix()
    return T


def _cyclic(n: int) -> list[np.ndarray]:
    return [_T((0, 0, 1), 360.0 * k / n) for k in range(1, n)]


def _dihedral(n: int) -> list[np.ndarray]:
    """C_n about z and the n half-turns about in-plane axes at k * 180 / n deg from x (the
    polygon has a vertex on x)."""
    return _cyclic(n) + [_T((math.cos(math.pi * k / n), math.sin(math.pi * k / n), 0), 180.0) for k in range(n)]


def _bumpy_box() -> trimesh.Trimesh:
    box = trimesh.creation.box([60, 40, 25])
    bumps = [trimesh.creation.box([8, 6, 5], transform=trimesh.transformations.translation_matrix(p))
             for p in ([20, 10, 14], [-15, -12, 14], [5, 22, 0])]
    return trimesh.util.concatenate([box, *bumps])


def _same_sets(found: np.ndarray, expected: list[np.ndarray] | np.ndarray, pts: np.ndarray,
               tol: float = TOL_MM) -> tuple[list[int], list[int]]:
    """(indices of expected transforms not found, indices of found ones not expected)."""
    def close(A: np.ndarray, B: np.ndarray) -> bool:
        return float(np.linalg.norm(pts @ (A[:3, :3] - B[:3, :3]).T + (A[:3, 3] - B[:3, 3]), axis=1).max()) < tol

    exp = list(expected)
    missing = [i for i, E in enumerate(exp) if not any(close(E, F) for F in found)]
    extra = [i for i, F in enumerate(found) if not any(close(F, E) for E in exp)]
    return missing, extra


def _check_discrete(res: sym.SymmetryResult, expected: list[np.ndarray], mesh: trimesh.Trimesh) -> None:
    missing, extra = _same_sets(res.transforms, expected, mesh.vertices)
    assert not missing and not extra, (f"missing {[np.round(expected[i], 3).tolist() for i in missing]}, "
                                       f"extra {[np.round(res.transforms[i], 3).tolist() for i in extra]}")
    assert len(res.discrete) == len(expected)
    for d in res.discrete:  # every reported transform maps the surface onto itself (exact distance)
        moved = mesh.vertices @ d.T[:3, :3].T + d.T[:3, 3]
        assert trimesh.proximity.closest_point(mesh, moved)[1].max() < TOL_MM
        assert d.residual_max < TOL_MM


@pytest.mark.parametrize("n", [3, 5, 7])
def test_cyclic_group_of_a_chiral_frustum(n):
    mesh = _frustum(_chiral_star(n, 40, 22), 30, 0.6)
    res = sym.find_symmetries(mesh)
    assert not res.continuous
    _check_discrete(res, _cyclic(n), mesh)
    assert res.group_order == n
    assert max(d.order for d in res.discrete) == n


@pytest.mark.parametrize("n", [3, 6])
def test_dihedral_group_of_a_regular_prism(n):
    mesh = _frustum(_regular_polygon(n, 35), 20, 1.0)
    res = sym.find_symmetries(mesh)
    assert not res.continuous
    _check_discrete(res, _dihedral(n), mesh)
    assert res.group_order == 2 * n


def test_dihedral_group_in_a_general_frame():
    """D5 prism rotated and moved off the origin: the symmetries are A T A^-1."""
    A = np.eye(4)
    A[:3, :3] = Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix()
    A[:3, 3] = [10.0, -5.0, 3.0]
    mesh = _frustum(_regular_polygon(5, 35), 20, 1.0)
    mesh.apply_transform(A)
    res = sym.find_symmetries(mesh)
    _check_discrete(res, [A @ T @ np.linalg.inv(A) for T in _dihedral(5)], mesh)


def test_cube_has_the_24_rotations_of_the_octahedral_group():
    mesh = trimesh.creation.box([40, 40, 40])
    res = sym.find_symmetries(mesh)
    O = Rotation.create_group("O").as_matrix()
    expected = [np.block([[R, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]) for R in O
                if not np.allclose(R, np.eye(3))]
    _check_discrete(res, expected, mesh)
    assert res.inertia_case == "triple" and res.group_order == 24


def _line_distance(a1, o1, a2, o2) -> float:
    """Distance between two (nearly parallel) lines, measured at o1."""
    a2 = np.asarray(a2) / np.linalg.norm(a2)
    d = np.asarray(o1) - np.asarray(o2)
    return float(np.linalg.norm(d - (d @ a2) * a2))


def test_cylinder_is_continuous_with_one_half_turn_across():
    mesh = trimesh.creation.cylinder(radius=25, height=70, sections=128)
    res = sym.find_symmetries(mesh)
    assert len(res.continuous) == 1
    c = res.continuous[0]
    assert abs(abs(c.axis[2]) - 1) < 1e-6 and _line_distance(c.axis, c.offset, [0, 0, 1], [0, 0, 0]) < 1e-6
    # BOP form: the continuous rotations combined with one half-turn across the axis
    assert len(res.discrete) == 1 and res.group_order == 2
    R = res.discrete[0].T[:3, :3]
    assert np.isclose(np.trace(R), -1.0, atol=1e-6) and R[2, 2] == pytest.approx(-1.0, abs=1e-6)
    info = res.apply_to(bop.compute_model_info(mesh.vertices))
    Rs, ts = symmetry_transforms(info)
    flips = Rs[:, 2, 2] < 0
    assert 0.45 < flips.mean() < 0.55  # half of the poses upside down
    for k in np.random.default_rng(0).choice(len(Rs), 6, replace=False):
        assert trimesh.proximity.closest_point(mesh, mesh.vertices @ Rs[k].T + ts[k])[1].max() < TOL_MM


def test_cone_is_continuous_only():
    mesh = trimesh.creation.cone(radius=30, height=40, sections=128)
    res = sym.find_symmetries(mesh)
    assert len(res.continuous) == 1 and not res.discrete
    c = res.continuous[0]
    assert abs(abs(c.axis[2]) - 1) < 1e-6 and _line_distance(c.axis, c.offset, [0, 0, 1], [0, 0, 0]) < 1e-6
    assert c.residual_max < TOL_MM


def test_irregular_box_with_bumps_has_no_symmetry():
    res = sym.find_symmetries(_bumpy_box())
    assert not res.discrete and not res.continuous and res.group_order == 1


# --- the built-in parts and the LM-O scans ---------------------------------------------------------

@pytest.fixture(scope="module")
def builtin_results(builtin_set) -> dict[int, tuple[sym.SymmetryResult, trimesh.Trimesh]]:
    out = {}
    for i in builtin_set.obj_ids:
        mesh = bop.load_model(builtin_set.model_path(i))
        out[i] = sym.find_symmetries(mesh, tol_mm=TOL_MM), mesh
    return out


def test_builtin_parts_get_exactly_their_annotations(builtin_set, builtin_results):
    for i in builtin_set.obj_ids:
        info = builtin_set.infos[i]
        res, mesh = builtin_results[i]
        name = builtin_set.names[i]
        assert len(res.continuous) == len(info.symmetries_continuous), name
        for c, a in zip(res.continuous, info.symmetries_continuous):
            assert np.linalg.norm(np.cross(c.axis, a.axis)) < 1e-6, name
            assert _line_distance(c.axis, c.offset, a.axis, a.offset) < TOL_MM, name
        if info.symmetries_continuous:  # none of the built-in turned parts is symmetric top to bottom
            assert not res.discrete, name
            continue
        _check_discrete(res, list(info.symmetries_discrete), mesh)
        for F in res.transforms:  # about coordinate axes through the origin: the exact values
            A = min(info.symmetries_discrete, key=lambda A: np.abs(F - A).max())
            if np.allclose(A, np.round(A), atol=1e-12):
                assert np.array_equal(F, np.round(A) + 0.0), (name, F.tolist())


def test_builtin_annotation_with_a_missing_element_is_reported(builtin_set, builtin_results):
    """compare_annotation sees the hex nut's half-turn missing from a partial annotation."""
    i = next(k for k, n in builtin_set.names.items() if n == "hex_nut")
    info = builtin_set.infos[i]
    res, mesh = builtin_results[i]
    for k in builtin_set.obj_ids:
        assert sym.compare_annotation(*builtin_results[k][:1], builtin_set.infos[k],
                                      builtin_results[k][1].vertices) == (0, 0), k
    keep = ~np.isclose(np.trace(info.symmetries_discrete[:, :3, :3], axis1=1, axis2=2), -1.0)
    partial = bop.ModelInfo(info.diameter, info.min, info.size, info.symmetries_discrete[keep])
    assert sym.compare_annotation(res, partial, mesh.vertices) == (0, 1)


def test_lmo_scans_get_the_bop_symmetries(lmo_dev):
    """With the scan tolerance, eggbox (10) and glue (11) get BOP's half-turn, the others
    nothing; with the CAD tolerance the noisy scans get nothing at all."""
    models = lmo_dev / "models"
    infos = bop.read_models_info(models / "models_info.json")
    assert {i for i, x in infos.items() if x.is_symmetric} == {10, 11}
    for i, info in sorted(infos.items()):
        mesh = bop.load_model(bop.model_path(models, i))
        res = sym.find_symmetries(mesh, scan_tol=sym.SCAN_TOL)
        assert not res.continuous, i
        assert len(res.discrete) == len(info.symmetries_discrete), (i, [np.degrees(d.angle) for d in res.discrete])
        for d, T in zip(res.discrete, info.symmetries_discrete):
            ang = np.degrees(Rotation.from_matrix(T[:3, :3].T @ d.T[:3, :3]).magnitude())
            disp = np.linalg.norm(mesh.vertices @ (T[:3, :3] - d.T[:3, :3]).T + (T[:3, 3] - d.T[:3, 3]), axis=1)
            assert ang < 4.0 and disp.max() < 0.05 * info.diameter, (i, ang, disp.max())
            assert d.residual_q <= sym.SCAN_TOL * info.diameter and d.residual_max > TOL_MM  # noisy, but robustly fine
    res = sym.find_symmetries(bop.load_model(bop.model_path(models, 10)))
    assert not res.discrete and not res.continuous


# --- pieces --------------------------------------------------------------------------------------

def test_exact_distances_match_trimesh(builtin_set, lmo_dev):
    rng = np.random.default_rng(1)
    for path in (builtin_set.model_path(10), lmo_dev / "models" / "obj_000012.ply"):
        mesh = bop.load_model(path)
        pts = np.concatenate([mesh.vertices[rng.choice(len(mesh.vertices), 300)] + rng.normal(0, 1, (300, 3)),
                              rng.uniform(mesh.bounds[0] - 20, mesh.bounds[1] + 20, (300, 3))])
        ref = trimesh.proximity.closest_point(mesh, pts)[1]
        assert np.abs(sym.MeshDistance(mesh.vertices, mesh.faces)(pts) - ref).max() < 1e-6


def test_diameter_and_moments():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(3000, 3)) * [30, 20, 10]
    assert sym.diameter(pts) == pytest.approx(bop.compute_model_info(pts).diameter, abs=1e-9)
    box = trimesh.creation.box([60, 40, 20])
    c, M, area = sym.surface_moments(box.vertices, box.faces)
    assert np.allclose(c, 0, atol=1e-12) and area == pytest.approx(2 * (60 * 40 + 60 * 20 + 40 * 20))
    samples = trimesh.sample.sample_surface(box, 200000, seed=0)[0]
    assert np.allclose(M, samples.T @ samples / len(samples), rtol=0.02, atol=1.0)
    assert sym.principal_axes(M)[2] == "distinct"
    assert sym.principal_axes(sym.surface_moments(*_cube_arrays())[1])[2] == "triple"


def _cube_arrays() -> tuple[np.ndarray, np.ndarray]:
    b = trimesh.creation.box([30, 30, 30])
    return b.vertices, b.faces


def test_degenerate_mesh_is_a_value_error():
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="non-zero area"):
        sym.find_symmetries(flat)
    with pytest.raises(ValueError):
        sym.find_symmetries(_bumpy_box(), tol_mm=0)


# --- evaluate symmetries -------------------------------------------------------------------------

def _cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    from evaluation.cli import main

    monkeypatch.setattr(sys, "argv", ["evaluate", "symmetries", *args])
    with pytest.raises(SystemExit) as e:
        main()
    out = capsys.readouterr()
    return int(e.value.code or 0), out.out, out.err


def _models(builtin_set, tmp_path: Path, ids: list[int]) -> Path:
    d = tmp_path / "models"
    d.mkdir()
    for i in ids:
        shutil.copy(builtin_set.model_path(i), d)
    raw = json.loads((builtin_set.models_dir / "models_info.json").read_text())
    (d / "models_info.json").write_text(json.dumps({k: v for k, v in raw.items() if int(k) in ids}))
    return d


def test_cli_prints_and_reports_without_touching_models_info(builtin_set, tmp_path, monkeypatch, capsys):
    d = _models(builtin_set, tmp_path, [7, 13])
    before = (d / "models_info.json").read_bytes()
    rc, out, err = _cli(monkeypatch, capsys, str(d), "--obj-ids", "7", "--obj-ids", "13", "--out",
                        str(tmp_path / "rep.json"))
    assert rc == 0, err
    assert "obj 7: 1 discrete, 0 continuous" in out and "obj 13: 0 discrete, 0 continuous" in out
    assert out.count("models_info.json: same symmetries") == 2
    assert (d / "models_info.json").read_bytes() == before
    rep = json.loads((tmp_path / "rep.json").read_text())
    o7 = rep["objects"]["7"]
    assert len(o7["symmetries_discrete"]) == 1 and o7["residuals_discrete"][0]["order"] == 2
    assert o7["residuals_discrete"][0]["residual_max_mm"] < TOL_MM and o7["seconds"] > 0
    assert rep["objects"]["13"].get("symmetries_discrete") is None


def test_cli_write_updates_models_info_in_place(builtin_set, tmp_path, monkeypatch, capsys):
    d = _models(builtin_set, tmp_path, [7, 8, 13])
    raw = json.loads((d / "models_info.json").read_text())
    raw["7"].pop("symmetries_discrete")
    raw["7"]["note"] = "kept"
    raw["8"]["note"] = "not selected, untouched"
    del raw["13"]  # the PLY has no entry yet: one is made
    (d / "models_info.json").write_text(json.dumps(raw))
    rc, out, err = _cli(monkeypatch, capsys, str(d), "--obj-ids", "7,13", "--write")
    assert rc == 0, err
    assert "differs (0 annotated not found, 1 new)" in out and "updated" in out
    new = json.loads((d / "models_info.json").read_text())
    assert new["7"]["note"] == "kept" and new["8"] == raw["8"]
    infos = bop.read_models_info(d / "models_info.json")
    missing, extra = _same_sets(infos[7].symmetries_discrete, builtin_set.infos[7].symmetries_discrete,
                                bop.load_model(bop.model_path(d, 7)).vertices)
    assert not missing and not extra
    assert infos[13].diameter == pytest.approx(builtin_set.infos[13].diameter, abs=1e-6)
    assert not infos[13].is_symmetric and "symmetries_discrete" not in new["13"]
    assert not list(d.glob(".*tmp*"))  # the atomic writer's temporary is gone


def test_cli_bad_input_is_one_line_exit_2(builtin_set, tmp_path, monkeypatch, capsys):
    d = _models(builtin_set, tmp_path, [7])
    rc, _, err = _cli(monkeypatch, capsys, str(d), "--obj-ids", "7,99")
    assert rc == 2 and "models_info.json: field '99': unknown object id 99" in err and err.count("\n") == 1
    rc, _, err = _cli(monkeypatch, capsys, str(d), "--obj-ids", "seven")
    assert rc == 2 and "--obj-ids" in err and err.count("\n") == 1
    (d / "obj_000007.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    rc, _, err = _cli(monkeypatch, capsys, str(d))
    assert rc == 2 and "obj_000007.ply: field 'mesh'" in err and err.count("\n") == 1
    (d / "obj_000007.ply").unlink()
    rc, _, err = _cli(monkeypatch, capsys, str(d))
    assert rc == 2 and "obj_000007.ply: model file not found" in err
    (d / "models_info.json").unlink()
    r = subprocess.run([str(BIN / "evaluate"), "symmetries", str(d)], capture_output=True, text=True, timeout=120,
                       check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "models_info.json: file not found" in r.stderr


def test_cli_defaults_are_the_library_defaults():
    import inspect

    from evaluation.cli import symmetries_cmd

    p = inspect.signature(symmetries_cmd).parameters
    assert p["tol"].default == sym.TOL_MM
    assert p["scan_tol"].default == sym.SCAN_TOL and p["scan_quantile"].default == sym.SCAN_QUANTILE
