"""test_targets_bop19.json, BOP19 results (CSV and JSON) and the uncertainty sidecar."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation import bop
from evaluation.bop import Estimate, FormatError, Target, Uncertainty


def test_targets_round_trip_and_real_file(tmp_path, lmo_dev):
    ts = [Target(2, 3, 5, 1), Target(1, 0, 1, 2)]
    bop.write_targets(tmp_path / "t.json", ts)
    assert bop.read_targets(tmp_path / "t.json") == sorted(ts, key=lambda t: (t.scene_id, t.im_id, t.obj_id))
    real = bop.read_targets(bop.targets_path(lmo_dev, "test"))
    assert len(real) == 144 and real[0] == Target(scene_id=2, im_id=3, obj_id=1, inst_count=1)


def test_targets_bad_and_duplicate(tmp_path):
    p = tmp_path / "t.json"
    p.write_text('[{"scene_id": 1, "im_id": 0, "obj_id": 1}]')
    with pytest.raises(FormatError, match=r"field '\[0\].inst_count': missing"):
        bop.read_targets(p)
    p.write_text(json.dumps([{"scene_id": 1, "im_id": 0, "obj_id": 1, "inst_count": 1}] * 2))
    with pytest.raises(FormatError, match="duplicate target"):
        bop.read_targets(p)


def _ests() -> list[Estimate]:
    rng = np.random.default_rng(1)
    out = []
    for k in range(4):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        out.append(Estimate(scene_id=2, im_id=k // 2, obj_id=k + 1, score=float(rng.uniform()), R=R,
                            t=rng.normal(size=3) * 100 + [0, 0, 1000], time=0.25 + k // 2))
    return out


@pytest.mark.parametrize("ext", ["csv", "json"])
def test_results_round_trip_is_bit_exact(tmp_path, ext):
    p = tmp_path / f"prima6d_lmo-test.{ext}"
    ests = _ests()
    bop.write_results(p, ests)
    back = bop.read_results(p)
    assert len(back) == len(ests)
    for a, b in zip(ests, back):
        assert (a.scene_id, a.im_id, a.obj_id, a.score, a.time) == (b.scene_id, b.im_id, b.obj_id, b.score, b.time)
        assert np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)


def test_csv_layout_is_bop19(tmp_path):
    p = tmp_path / "m_lmo-test.csv"
    bop.write_results(p, [Estimate(2, 3, 1, 0.5, np.eye(3), np.array([1.0, 2.0, 3.0]), 0.1)])
    lines = p.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    assert lines[1] == "2,3,1,0.5,1.0 0.0 0.0 0.0 1.0 0.0 0.0 0.0 1.0,1.0 2.0 3.0,0.1"


def test_csv_without_header_and_bad_rows(tmp_path):
    p = tmp_path / "m_lmo-test.csv"
    p.write_text("2,3,1,0.5,1 0 0 0 1 0 0 0 1,1 2 3,0.1\n")
    assert bop.read_results(p)[0].obj_id == 1
    cases = {
        "2,3,1,0.5,1 0 0 0 1 0 0 0 1,1 2 3\n": "field 'line 1': expected 7 comma-separated fields",
        "2,3,1,nan,1 0 0 0 1 0 0 0 1,1 2 3,0.1\n": "line 1.score",
        "2,3,1,0.5,1 0 0 0 1 0 0 0,1 2 3,0.1\n": "line 1.R",
        "2,3,1,0.5,2 0 0 0 2 0 0 0 2,1 2 3,0.1\n": "line 1.R': not a rotation",
        "2,x,1,0.5,1 0 0 0 1 0 0 0 1,1 2 3,0.1\n": "line 1.im_id",
        "2,3,1,0.5,1 0 0 0 1 0 0 0 1,1 2 3,0.1\n2,3,2,0.5,1 0 0 0 1 0 0 0 1,1 2 3,0.7\n": "one time per image",
    }
    for text, msg in cases.items():
        p.write_text(text)
        with pytest.raises(FormatError, match=msg.replace("(", r"\(").replace(".", r"\.")):
            bop.read_results(p)


def test_results_file_names():
    assert bop.parse_results_name("prima6d_lmo-test.csv") == ("prima6d", "lmo", "test")
    assert bop.parse_results_name("a/b/cosypose-pbr_tless-test-primesense.csv") == ("cosypose-pbr", "tless",
                                                                                    "test-primesense")
    assert bop.results_name("prima6d", "ycbv", "test") == "prima6d_ycbv-test.csv"
    with pytest.raises(ValueError):
        bop.results_name("prima_6d", "ycbv", "test")
    with pytest.raises(FormatError, match="METHOD_DATASET-SPLIT"):
        bop.parse_results_name("results.csv")


def _unc(e: Estimate, k: int) -> Uncertainty:
    valid = np.array([True, k % 2 == 0, False])
    sigma = np.array([0.1, 0.3, 0.9]) * (k + 1)
    svn = float(np.linalg.norm(sigma[valid])) if valid.any() else float("inf")
    kp = np.arange(84, dtype=float).reshape(3, 14, 2) + k
    return Uncertainty(e.scene_id, e.im_id, e.obj_id, sigma, valid, svn, kp)


def test_uncertainty_sidecar_round_trip_and_consistency(tmp_path):
    ests = _ests()
    res = tmp_path / "prima6d_lmo-test.csv"
    bop.write_results(res, ests)
    side = bop.uncertainty_path(res)
    assert side.name == "prima6d_lmo-test.uncertainty.json"
    recs = [_unc(e, k) for k, e in enumerate(ests)]
    recs[3] = Uncertainty(**{**recs[3].__dict__, "valid_axes": np.zeros(3, bool), "sigma_valid_norm": float("inf")})
    bop.write_uncertainty(side, res.name, recs)
    back = bop.read_uncertainty(side, bop.read_results(res))
    assert len(back) == 4 and back[3].sigma_valid_norm == float("inf")
    assert np.array_equal(back[1].keypoints, recs[1].keypoints) and back[0].valid_axes.tolist() == [True, True, False]
    # a sidecar of another results file does not pass
    with pytest.raises(FormatError, match="differ from results row 0"):
        bop.read_uncertainty(side, ests[1:] + ests[:1])
    with pytest.raises(FormatError, match="4 rows for 5 estimates"):
        bop.read_uncertainty(side, ests + ests[:1])


def test_uncertainty_sidecar_depth_refined_is_optional_and_checked(tmp_path):
    import json

    ests = _ests()
    res = tmp_path / "prima6d_lmo-test.csv"
    bop.write_results(res, ests)
    side = bop.uncertainty_path(res)
    recs = [_unc(e, k) for k, e in enumerate(ests)]
    recs[2] = Uncertainty(**{**recs[2].__dict__, "depth_refined": True})
    bop.write_uncertainty(side, res.name, recs)
    assert [u.depth_refined for u in bop.read_uncertainty(side, ests)] == [False, False, True, False]
    d = json.loads(side.read_text())
    for r in d["estimates"]:  # a sidecar written before the field existed
        del r["depth_refined"]
    side.write_text(json.dumps(d))
    assert not any(u.depth_refined for u in bop.read_uncertainty(side, ests))
    d["estimates"][1]["depth_refined"] = "yes"
    side.write_text(json.dumps(d))
    with pytest.raises(FormatError, match=r"estimates\[1\]\.depth_refined"):
        bop.read_uncertainty(side, ests)


def test_targets_path_follows_the_bop_rule(tmp_path):
    # BOP: DATASET/{split type}_targets_{protocol}.json, the split type being the split
    # name before its first underscore (T-LESS's test_primesense is a test split)
    assert bop.targets_path(tmp_path, "test") == tmp_path / "test_targets_bop19.json"
    assert bop.targets_path(tmp_path, "test_primesense") == tmp_path / "test_targets_bop19.json"
    assert bop.targets_path(tmp_path, "val") == tmp_path / "val_targets_bop19.json"
    assert bop.targets_path(tmp_path, "test", "bop24") == tmp_path / "test_targets_bop24.json"
