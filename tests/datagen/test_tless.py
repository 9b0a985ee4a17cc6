"""The T-LESS path a user takes: ``datagen render --objects tless --bop-root DIR`` with
configs/datagen/tless.yaml, on a stand-in folder with BOP's T-LESS naming and layout
(the real models are not available here): models_cad/ (or models/), models_eval/,
obj_000001.ply ... in mm, models_info.json with symmetries, camera_primesense.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from evaluation import bop
from tests.cli import run

REPO = Path(__file__).resolve().parents[2]
TLESS = REPO / "configs" / "datagen" / "tless.yaml"
#: BOP's camera_primesense.json of T-LESS (720 x 540).
PRIMESENSE = {"cx": 360.0, "cy": 270.0, "depth_scale": 0.1, "fx": 1075.65091572, "fy": 1073.90347929,
              "height": 540, "width": 720}
SMALL = ["--set", "camera.width=144", "--set", "camera.height=108", "--set", "render.spp=2",
         "--set", "images_per_scene=1", "--set", "room.texture_size=32"]


def _half_turn(axis: int) -> list[float]:
    R = -np.eye(3)
    R[axis, axis] = 1.0
    T = np.eye(4)
    T[:3, :3] = R
    return [float(v) for v in T.ravel()]


def _stand_in(root: Path, models: str = "models_cad") -> dict[int, dict]:
    """root/tless/{models,models_eval}/ with three parts: a 60 x 40 x 30 mm box (three
    half-turn symmetries), a cylinder r 20 mm, h 50 mm (continuous about z, and a
    half-turn about x), and an asymmetric pair of boxes."""
    box = trimesh.creation.box((60.0, 40.0, 30.0))
    cyl = trimesh.creation.cylinder(radius=20.0, height=50.0, sections=48)
    a, b = trimesh.creation.box((50.0, 20.0, 20.0)), trimesh.creation.box((20.0, 20.0, 30.0))
    b.apply_translation((15.0, 0.0, 25.0))
    ell = trimesh.util.concatenate([a, b])
    ell.apply_translation(-ell.bounds.mean(0))
    infos = {
        1: {"symmetries_discrete": [_half_turn(0), _half_turn(1), _half_turn(2)]},
        2: {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
            "symmetries_discrete": [_half_turn(0)]},
        3: {},
    }
    for i, mesh in zip(infos, (box, cyl, ell), strict=True):
        lo, hi = mesh.bounds
        v = mesh.vertices
        infos[i] |= {"diameter": float(np.max(np.linalg.norm(v[:, None] - v[None], axis=2))),
                     "min_x": lo[0], "min_y": lo[1], "min_z": lo[2],
                     "size_x": hi[0] - lo[0], "size_y": hi[1] - lo[1], "size_z": hi[2] - lo[2]}
    for sub in (models, "models_eval"):
        d = root / "tless" / sub
        d.mkdir(parents=True)
        for i, mesh in zip(infos, (box, cyl, ell), strict=True):
            (d / f"obj_{i:06d}.ply").write_bytes(mesh.export(file_type="ply", encoding="ascii"))
        (d / "models_info.json").write_text(json.dumps({str(i): v for i, v in infos.items()}, indent=1))
    (root / "tless" / "camera_primesense.json").write_text(json.dumps(PRIMESENSE))
    return infos


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> tuple[Path, Path, object]:
    root = tmp_path_factory.mktemp("bop")
    _stand_in(root)
    out = root / "out"
    r = run("datagen", "render", "--objects", "tless", "--bop-root", root, "--dataset", out, "--config", TLESS,
            "--scenes", "1", *SMALL, timeout=600)
    return root, out, r


def test_render_tless_from_a_bop_folder(rendered):
    root, out, r = rendered
    assert r.returncode == 0, r.stderr
    # the models come from models_cad/ (T-LESS's name), the eval models from models_eval/
    src = json.loads((root / "tless" / "models_cad" / "models_info.json").read_text())
    assert json.loads((out / "models" / "models_info.json").read_text()) == src
    assert sorted(p.name for p in (out / "models_eval").glob("*.ply")) == [f"obj_{i:06d}.ply" for i in (1, 2, 3)]
    # the Primesense camera at a fifth of its size: fx 1075.65 / 5 (fy := fx), centre (72, 54)
    cam = bop.read_camera_json(out / "camera.json")
    assert (cam.width, cam.height, cam.depth_scale) == (144, 108, 0.1)
    assert np.allclose(cam.K, [[1075.65 / 5, 0, 72.0], [0, 1075.65 / 5, 54.0], [0, 0, 1]], atol=0.01)
    # several instances of a part, at most max_instances (3) each; 3 ids x 3 < per_scene's 12: said once
    gt = bop.read_scene_gt(bop.scene_dir(out, "train_pbr", 0) / "scene_gt.json")[0]
    ids = [g.obj_id for g in gt]
    assert set(ids) <= {1, 2, 3} and max(ids.count(i) for i in set(ids)) <= 3 and 6 <= len(ids) <= 9
    assert r.stderr.count("objects.max_instances 3 allow 9") == 1
    # distances of T-LESS's test images (650-940 mm) to the look-at point: the objects' depths
    z = np.array([g.t[2] for g in gt])
    assert 400 < z.min() and z.max() < 1200


def test_primesense_camera_file_by_set(rendered, tmp_path):
    root, _, _ = rendered
    out = tmp_path / "ds"
    r = run("datagen", "render", "--objects", "tless", "--bop-root", root, "--dataset", out, "--config", TLESS,
            "--scenes", "1", *SMALL, "--set", f"camera.bop_camera={root / 'tless' / 'camera_primesense.json'}",
            "--set", "objects.per_scene=[3, 4]", timeout=600)
    assert r.returncode == 0, r.stderr
    cam = bop.read_camera_json(out / "camera.json")
    assert cam.width == 144 and np.isclose(cam.K[0, 0], 1075.65091572 / 5) and np.isclose(cam.K[1, 2], 54.0)


def test_objects_list_reads_models_or_models_cad(tmp_path):
    _stand_in(tmp_path, models="models")  # an older layout: models/ instead of models_cad/
    r = run("datagen", "objects", "list", "--objects", "tless", "--bop-root", tmp_path, env_extra={"COLUMNS": "160"})
    assert r.returncode == 0, r.stderr
    rows = {line.split("│")[1].strip(): line for line in r.stdout.splitlines() if line.count("│") > 3}
    assert "discrete" in rows["1"] and "continuous" in rows["2"] and "none" in rows["3"], r.stdout
    assert "78.1" in rows["1"] and "64.0" in rows["2"]  # diameters: sqrt(60²+40²+30²), sqrt(40²+50²)


def test_missing_tless_says_where_it_looked_and_where_to_get_it(tmp_path):
    r = run("datagen", "render", "--objects", "tless", "--bop-root", tmp_path, "--dataset", tmp_path / "o",
            "--config", TLESS)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"looked for {tmp_path / 'tless'}" in r.stderr and "https://bop.felk.cvut.cz/datasets/" in r.stderr
    assert not (tmp_path / "o").exists()
    (tmp_path / "tless").mkdir()  # a folder without the models zip
    r = run("datagen", "render", "--objects", "tless", "--bop-root", tmp_path, "--dataset", tmp_path / "o",
            "--config", TLESS)
    assert r.returncode == 2 and "models_cad/models_info.json" in r.stderr and "bop.felk.cvut.cz" in r.stderr
