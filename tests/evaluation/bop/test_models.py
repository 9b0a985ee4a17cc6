"""models_info.json and PLY models: round trips, bop_toolkit compatibility, bad input."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from evaluation import bop
from evaluation.bop import ContinuousSymmetry, FormatError, ModelInfo

# bop_toolkit's load_ply parses only these binary property types.
BOP_PLY_TYPES = {"float": ("f", 4), "double": ("d", 8), "int": ("i", 4), "uchar": ("B", 1)}


def bop_style_load_ply(path):
    """Independent reader with bop_toolkit.inout.load_ply's rules (binary branch)."""
    f = open(path, "rb")
    n_pts = n_faces = 0
    pt_props, face_props, section = [], [], None
    while True:
        line = f.readline().decode("utf8").rstrip("\n")
        if line.startswith("element vertex"):
            n_pts, section = int(line.split()[-1]), "v"
        elif line.startswith("element face"):
            n_faces, section = int(line.split()[-1]), "f"
        elif line.startswith("property list") and section == "f":
            e = line.split()
            assert e[-1] == "vertex_indices"
            face_props = [("n", e[2])] + [(f"i{k}", e[3]) for k in range(3)]
        elif line.startswith("property") and section == "v":
            pt_props.append((line.split()[-1], line.split()[-2]))
        elif line.startswith("format"):
            assert "binary_little_endian" in line
        elif line.startswith("end_header"):
            break
    for _, t in pt_props + face_props:
        assert t in BOP_PLY_TYPES, f"bop_toolkit cannot parse PLY type {t}"
    pts = np.zeros((n_pts, len(pt_props)))
    for i in range(n_pts):
        for j, (_, t) in enumerate(pt_props):
            fmt, size = BOP_PLY_TYPES[t]
            pts[i, j] = struct.unpack("<" + fmt, f.read(size))[0]
    faces = np.zeros((n_faces, 3), int)
    for i in range(n_faces):
        vals = [struct.unpack("<" + BOP_PLY_TYPES[t][0], f.read(BOP_PLY_TYPES[t][1]))[0] for _, t in face_props]
        assert vals[0] == 3
        faces[i] = vals[1:]
    assert f.read() == b""
    return [p for p, _ in pt_props], pts, faces


def _info_sym() -> ModelInfo:
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    T[:3, 3] = [0.5, -0.25, 0.0]
    return ModelInfo(diameter=101.5, min=np.array([-10.0, -20.0, -30.0]), size=np.array([20.0, 40.0, 60.0]),
                     symmetries_discrete=T[None],
                     symmetries_continuous=(ContinuousSymmetry(np.array([0.0, 0.0, 1.0]), np.array([0, 0, 5.0])),))


def test_models_info_round_trip(tmp_path):
    p = tmp_path / "models_info.json"
    infos = {1: _info_sym(), 12: ModelInfo(diameter=50.0, min=np.zeros(3), size=np.ones(3))}
    bop.write_models_info(p, infos)
    raw = json.loads(p.read_text())
    # BOP key names and layout (what bop_toolkit reads)
    assert set(raw["1"]) == {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z",
                             "symmetries_discrete", "symmetries_continuous"}
    assert len(raw["1"]["symmetries_discrete"][0]) == 16 and raw["1"]["symmetries_discrete"][0][3] == 0.5
    assert raw["1"]["symmetries_continuous"] == [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 5.0]}]
    assert "symmetries_discrete" not in raw["12"]
    back = bop.read_models_info(p)
    assert sorted(back) == [1, 12]
    assert back[1].diameter == 101.5 and np.array_equal(back[1].size, [20, 40, 60])
    assert np.array_equal(back[1].symmetries_discrete, infos[1].symmetries_discrete)
    assert np.array_equal(back[1].symmetries_continuous[0].offset, [0, 0, 5])
    assert back[1].is_symmetric and not back[12].is_symmetric


def test_reads_real_lmo_models_info(lmo_dev):
    infos = bop.read_models_info(lmo_dev / "models" / "models_info.json")
    assert sorted(infos) == [1, 5, 6, 8, 9, 10, 11, 12]
    assert infos[1].diameter == pytest.approx(102.099)
    assert infos[10].symmetries_discrete.shape == (1, 4, 4)
    assert infos[10].symmetries_discrete[0, 0, 3] == pytest.approx(0.232611)
    assert not infos[1].is_symmetric


@pytest.mark.parametrize("entry,field", [
    ({"min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1}, "3.diameter"),
    ({"diameter": -1, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1}, "3.diameter"),
    ({"diameter": 1, "min_x": "a", "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1}, "3.min_x"),
    ({"diameter": 1, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1,
      "symmetries_discrete": [[1] * 12]}, "3.symmetries_discrete[0]"),
    ({"diameter": 1, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1,
      "symmetries_discrete": [[2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1]]}, "3.symmetries_discrete[0]"),
    ({"diameter": 1, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1,
      "symmetries_continuous": [{"axis": [0, 0, 0], "offset": [0, 0, 0]}]}, "3.symmetries_continuous[0].axis"),
    ({"diameter": 1, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1, "size_z": 1,
      "symmetries_continuous": [{"axis": [0, 0, 1]}]}, "3.symmetries_continuous[0].offset"),
])
def test_models_info_bad_fields_are_named(tmp_path, entry, field):
    p = tmp_path / "models_info.json"
    p.write_text(json.dumps({"3": entry}))
    with pytest.raises(FormatError) as e:
        bop.read_models_info(p)
    assert e.value.field == field and "models_info.json" in str(e.value)
    assert "\n" not in str(e.value)


def test_models_info_non_integer_key(tmp_path):
    p = tmp_path / "models_info.json"
    p.write_text('{"obj1": {}}')
    with pytest.raises(FormatError, match="key is not an integer id"):
        bop.read_models_info(p)


def _tetra():
    v = np.array([[0, 0, 0], [30, 0, 0], [0, 40, 0], [0, 0, 50]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, f


def test_ply_round_trip_and_bop_readable(tmp_path):
    v, f = _tetra()
    n = np.tile([0.0, 0.0, 1.0], (4, 1))
    c = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]])
    p = tmp_path / "obj_000001.ply"
    bop.save_model(p, v, f, normals=n, colors=c, comments=("test",))
    names, pts, faces = bop_style_load_ply(p)
    assert names == ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"]
    assert np.array_equal(pts[:, :3], v) and np.array_equal(pts[:, 6:], c) and np.array_equal(faces, f)
    mesh = bop.load_model(p)
    assert np.array_equal(mesh.vertices, v) and np.array_equal(mesh.faces, f)
    # same input, same bytes
    p2 = tmp_path / "again.ply"
    bop.save_model(p2, v, f, normals=n, colors=c, comments=("test",))
    assert p.read_bytes() == p2.read_bytes()


def test_load_real_lmo_model_keeps_vertices(lmo_dev):
    mesh = bop.load_model(bop.model_path(lmo_dev / "models", 1))
    assert mesh.vertices.shape == (5841, 3) and mesh.faces.shape == (11678, 3)  # counts from the PLY header
    assert mesh.vertices[0] == pytest.approx([-23.0565, 17.4191, -6.756])


def test_ply_vertices_at_the_toolkits_precision(lmo_dev, tmp_path):
    """ASCII coordinates as float64 from their text (load_ply's float(...)), not rounded to
    float32 as trimesh reads them; binary ones as stored; unhandled layouts give None."""
    path = bop.model_path(lmo_dev / "models", 1)
    pts = bop.read_ply_vertices(path)
    assert pts.shape == (5841, 3) and pts.dtype == np.float64
    assert pts[0].tolist() == [-23.0565, 17.4191, -6.756]  # the first vertex line, exactly
    assert 0 < np.abs(pts - bop.load_model(path).vertices).max() < 1e-5
    v, f = _tetra()
    bop.save_model(tmp_path / "b.ply", v + 0.1, f, normals=np.tile([0.0, 0.0, 1.0], (4, 1)))
    assert np.array_equal(bop.read_ply_vertices(tmp_path / "b.ply"), (v + 0.1).astype(np.float32))
    (tmp_path / "c.ply").write_text("ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\n"
                                    "element vertex 0\nproperty float x\nend_header\n")
    assert bop.read_ply_vertices(tmp_path / "c.ply") is None


def test_load_model_bad_files(tmp_path):
    with pytest.raises(FormatError, match="model file not found"):
        bop.load_model(tmp_path / "obj_000001.ply")
    garbage = tmp_path / "obj_000002.ply"
    garbage.write_bytes(b"\x00\x01garbage, not a ply")
    with pytest.raises(FormatError, match="obj_000002.ply"):
        bop.load_model(garbage)
    empty = tmp_path / "obj_000003.ply"
    empty.write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
                     "property float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n")
    with pytest.raises(FormatError, match="obj_000003.ply"):
        bop.load_model(empty)
    nan = tmp_path / "obj_000004.ply"
    v, f = _tetra()
    v[1, 0] = np.nan
    bop.save_model(nan, v, f)
    with pytest.raises(FormatError, match="NaN"):
        bop.load_model(nan)


def test_compute_model_info_of_a_box():
    # corners of a 10 x 20 x 40 box: diameter = sqrt(10^2 + 20^2 + 40^2)
    corners = np.array([[x, y, z] for x in (-5, 5) for y in (-10, 10) for z in (-20, 20)], float)
    pts = np.concatenate([corners, np.random.default_rng(0).uniform([-5, -10, -20], [5, 10, 20], (500, 3))])
    info = bop.compute_model_info(pts)
    assert info.diameter == pytest.approx(np.sqrt(100 + 400 + 1600))
    assert np.allclose(info.min, [-5, -10, -20]) and np.allclose(info.size, [10, 20, 40])
