"""The built-in object set: composition, mesh quality, exact symmetry annotations,
evaluation models (the shipped files; their regeneration: test_builtin_build.py).

Symmetry checks (on the files as written, read back through evaluation.bop):
- soundness: every annotated transform (and sampled angles of every continuous
  symmetry) maps the surface onto itself within 0.5 mm (exact point-to-mesh distance);
- completeness: a dense sample of rotations, each refined to its nearest local
  optimum by ICP, finds no transform that maps the surface onto itself within 0.5 mm
  unless it is annotated; for asymmetric parts that means only the identity.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from evaluation import bop
from evaluation.geometry.symmetry import symmetry_transforms
from evaluation.geometry.transforms import axis_angle_to_matrix

TOL_MM = 0.5


def _mesh(builtin_set, obj_id: int, eval_models: bool = False) -> trimesh.Trimesh:
    return bop.load_model(builtin_set.model_path(obj_id, eval_models))


def _classes(builtin_set) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {"continuous": [], "discrete": [], "none": []}
    for i, info in builtin_set.infos.items():
        if info.symmetries_continuous:
            out["continuous"].append(i)
        elif len(info.symmetries_discrete):
            out["discrete"].append(i)
        else:
            out["none"].append(i)
    return out


def test_composition(builtin_set):
    assert len(builtin_set.obj_ids) >= 12
    cls = _classes(builtin_set)
    assert len(cls["continuous"]) >= 4 and len(cls["discrete"]) >= 4 and len(cls["none"]) >= 4
    # the discrete parts cover 2-, 4- and 6-fold rotations
    folds = set()
    for i in cls["discrete"]:
        R = builtin_set.infos[i].symmetries_discrete[:, :3, :3]
        ang = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
        folds.add(int(round(2 * math.pi / ang.min())))
    assert {2, 4, 6} <= folds


@pytest.mark.parametrize("eval_models", [False, True])
def test_sizes_and_models_info_match_the_meshes(builtin_set, eval_models):
    d = builtin_set.models_eval_dir if eval_models else builtin_set.models_dir
    infos = bop.read_models_info(d / "models_info.json")
    assert sorted(infos) == builtin_set.obj_ids
    for i, info in infos.items():
        v = _mesh(builtin_set, i, eval_models).vertices
        assert 40.0 <= info.diameter <= 200.0
        brute = max(cdist(v, v[k:k + 2000]).max() for k in range(0, len(v), 2000))  # all vertex pairs
        assert info.diameter == pytest.approx(brute, abs=1e-4)
        assert np.allclose(info.min, v.min(0), atol=1e-4) and np.allclose(info.size, np.ptp(v, 0), atol=1e-4)
        # centred on the bounding box (BOP models are)
        assert np.abs(info.min + info.size / 2).max() < (0.6 if eval_models else 1e-5)


def test_cad_meshes_are_watertight_outward_and_small(builtin_set):
    for i in builtin_set.obj_ids:
        m = _mesh(builtin_set, i)
        merged = trimesh.Trimesh(m.vertices, m.faces, process=True)
        assert merged.is_watertight and merged.is_winding_consistent, i
        assert merged.volume > 0, i  # outward normals
        assert len(m.vertices) < 3000, i  # cheap to render
        # stored vertex normals point outward like the faces
        assert np.all(np.einsum("ij,ij->i", m.vertex_normals, merged.vertex_normals) > 0)


def _surface_distance(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    return trimesh.proximity.closest_point(mesh, pts)[1]


def _probe_points(mesh: trimesh.Trimesh, n: int = 1500) -> np.ndarray:
    samples, _ = trimesh.sample.sample_surface(mesh, n, seed=7)
    return np.concatenate([mesh.vertices, samples])


def test_every_annotated_symmetry_maps_the_surface_onto_itself(builtin_set):
    for i in builtin_set.obj_ids:
        info = builtin_set.infos[i]
        mesh = _mesh(builtin_set, i)
        pts = _probe_points(mesh)
        Ts = [(T[:3, :3], T[:3, 3]) for T in info.symmetries_discrete]
        for sym in info.symmetries_continuous:
            for a in (0.37, 1.9, 3.3, 5.55):  # arbitrary angles, not multiples of the tessellation
                R = axis_angle_to_matrix(sym.axis, np.array([a]))[0]
                Ts.append((R, sym.offset - R @ sym.offset))
        for R, t in Ts:
            dev = _surface_distance(mesh, pts @ R.T + t).max()
            assert dev < TOL_MM, f"object {i}: annotated symmetry deviates {dev:.3f} mm"


def _icp_local_optima(mesh: trimesh.Trimesh, starts: np.ndarray, iters: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Point-to-point ICP of the surface onto itself from each start rotation (batched).

    Returns the refined R (B, 3, 3) and t (B, 3)."""
    dense, _ = trimesh.sample.sample_surface_even(mesh, 12000, seed=1)
    tree = cKDTree(dense)
    src, _ = trimesh.sample.sample_surface(mesh, 250, seed=2)
    R = starts.copy()
    t = np.zeros((len(R), 3))
    for _ in range(iters):
        moved = np.einsum("bij,nj->bni", R, src) + t[:, None]
        _, idx = tree.query(moved.reshape(-1, 3), workers=-1)
        dst = dense[idx].reshape(moved.shape)
        mu_s, mu_d = src.mean(0), dst.mean(1)
        H = np.einsum("ni,bnj->bij", src - mu_s, dst - mu_d[:, None])
        U, _, Vt = np.linalg.svd(H)
        D = np.ones((len(R), 3))
        D[:, 2] = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", U, Vt)))
        R = np.einsum("bji,bj,bkj->bik", Vt, D, U)
        t = mu_d - np.einsum("bij,j->bi", R, mu_s)
    return R, t


def _start_rotations() -> np.ndarray:
    """The 24 rotations of the cube, the 60 of the icosahedron and 300 random ones."""
    return np.concatenate([Rotation.create_group("O").as_matrix(), Rotation.create_group("I").as_matrix(),
                           Rotation.random(300, random_state=3).as_matrix()])


def _unannotated_symmetries(mesh: trimesh.Trimesh, info: bop.ModelInfo, starts: np.ndarray
                            ) -> tuple[list[tuple[np.ndarray, np.ndarray, float]], int]:
    """ICP optima that map the surface onto itself within TOL_MM but are not annotated.

    Returns ([(R, t, deviation mm), ...], number of optima at annotated transforms)."""
    R, t = _icp_local_optima(mesh, starts)
    probe = _probe_points(mesh, 600)
    probe_small = probe[np.linspace(0, len(probe) - 1, 200).astype(int)]
    dense_tree = cKDTree(trimesh.sample.sample_surface_even(mesh, 12000, seed=1)[0])
    Rs, ts = symmetry_transforms(info)  # identity included; continuous ones discretized
    step = 0.01 * info.diameter  # BOP's discretization: neighbours at most this apart
    bad, n_annotated = [], 0
    for Rk, tk in zip(R, t):
        # max displacement between this optimum and the nearest annotated transform
        disp = np.linalg.norm(np.einsum("sij,nj->sni", Rs - Rk, probe_small) + (ts - tk)[:, None], axis=2)
        if disp.max(axis=1).min() < step + 2 * TOL_MM:
            n_annotated += 1
            continue
        moved = probe @ Rk.T + tk
        if dense_tree.query(moved)[0].max() > 3.0:  # clearly not onto itself (samples ~1 mm apart)
            continue
        dev = float(_surface_distance(mesh, moved).max())
        if dev < TOL_MM:
            bad.append((Rk, tk, dev))
    return bad, n_annotated


def test_no_unannotated_symmetry_exists(builtin_set):
    starts = _start_rotations()
    for i in builtin_set.obj_ids:
        bad, n_annotated = _unannotated_symmetries(_mesh(builtin_set, i), builtin_set.infos[i], starts)
        assert n_annotated >= 1  # the search finds at least the identity
        assert not bad, (f"object {i} ({builtin_set.names[i]}) maps onto itself by unannotated transforms, e.g. "
                         f"R={np.round(bad[0][0], 3).tolist()} t={np.round(bad[0][1], 2).tolist()}")


def test_symmetry_search_detects_a_missing_annotation(builtin_set):
    """The completeness check can fail: drop the half-turn from the hex nut's C6 group."""
    i = next(k for k, n in builtin_set.names.items() if n == "hex_nut")
    info = builtin_set.infos[i]
    ang = np.arccos(np.clip((np.trace(info.symmetries_discrete[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1))
    keep = ~np.isclose(ang, np.pi)
    assert keep.sum() == 4
    partial = bop.ModelInfo(info.diameter, info.min, info.size, info.symmetries_discrete[keep])
    bad, _ = _unannotated_symmetries(_mesh(builtin_set, i), partial, _start_rotations())
    assert bad and all(np.isclose(np.trace(R), -1.0, atol=0.05) for R, _, _ in bad)  # all are the half-turn


def test_eval_models_follow_the_cad_surface(builtin_set):
    for i in builtin_set.obj_ids:
        cad, ev = _mesh(builtin_set, i), _mesh(builtin_set, i, eval_models=True)
        # BOP-like density: several thousand evenly spread vertices
        assert 2000 < len(ev.vertices) < 20000
        assert _surface_distance(cad, ev.vertices).max() < 1.0  # within the 1 mm remeshing cell
        back = _surface_distance(ev, _probe_points(cad, 2000))
        assert np.percentile(back, 99) < 1.0
        e = np.linalg.norm(ev.vertices[ev.edges_unique[:, 0]] - ev.vertices[ev.edges_unique[:, 1]], axis=1)
        assert np.median(e) < 5.0  # uniformly resampled, no long CAD slivers


def test_ply_headers_name_the_part(builtin_set):
    for i in builtin_set.obj_ids:
        head = builtin_set.model_path(i).read_bytes()[:400].decode("ascii", "replace")
        assert re.search(rf"comment prima6d builtin {builtin_set.names[i]}\n", head)
