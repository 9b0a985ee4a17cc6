"""``slam simulate`` + ``slam refine`` end to end on a tiny simulated scan, and the
one-line errors (exit 2) of bad inputs. Run in process through the console entry
point (``slam.cli.main``) so that gtsam is imported once."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from evaluation import bop
from slam import cli

N_OBJ, N_FRAMES = 4, 10


def _slam(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["slam", *map(str, args)])
    monkeypatch.setenv("COLUMNS", "160")
    with pytest.raises(SystemExit) as e:
        cli.main()
    out = capsys.readouterr()
    return int(e.value.code or 0), out.out, out.err


@pytest.fixture(scope="module")
def simdata(tmp_path_factory) -> Path:
    """A simulated scan (4 objects, 10 frames, noisy joints, PnP-like noise: 10 x larger
    along the line of sight), written once."""
    d = tmp_path_factory.mktemp("sim")
    mp = pytest.MonkeyPatch()
    mp.setattr(sys, "argv", ["slam", "simulate", "--out", str(d), "--n-objects", str(N_OBJ), "--frames",
                             str(N_FRAMES), "--seed", "4", "--joint-noise-deg", "0.02", "--range-ratio", "10"])
    with pytest.raises(SystemExit) as e:
        cli.main()
    mp.undo()
    assert e.value.code in (0, None)
    return d


def _centre_errors(data: Path, results: Path) -> list[float]:
    """Translation errors (mm) of every estimate against the GT instance of its object id
    nearest to it (synthetic models have their centre at the origin)."""
    gt = bop.read_scene_gt(bop.scene_dir(data, "test", 1) / "scene_gt.json")
    out = []
    for e in bop.read_results(results):
        out.append(min(np.linalg.norm(g.t - e.t) for g in gt[e.im_id] if g.obj_id == e.obj_id))
    return out


def test_isotropic_factors_lose_on_depth_errors(simdata, tmp_path, monkeypatch, capsys):
    """The paper's isotropic object factor (objects.range_ratio 1) on the same PnP-like
    noise: its gate splits instances whose depths disagree, and its mean keeps the depth
    error; the default (line of sight) factor's error is less than half of it."""
    single = simdata / "sim_sim-test.csv"
    errs = {}
    for k in ("1", "30"):
        out = tmp_path / f"k{k}_sim-test.csv"
        code, _, err = _slam(monkeypatch, capsys, "refine", "--dataset", simdata, "--results", single, "--out", out,
                             "--set", f"objects.range_ratio={k}", "--quiet")
        assert code == 0, err
        errs[k] = np.mean(_centre_errors(simdata, out))
    assert errs["30"] < 0.5 * errs["1"]


def test_refine_end_to_end(simdata, tmp_path, monkeypatch, capsys):
    single = simdata / "sim_sim-test.csv"
    out = tmp_path / "simslam_sim-test.csv"
    code, stdout, err = _slam(monkeypatch, capsys, "refine", "--dataset", simdata, "--results", single, "--out", out)
    assert code == 0, err
    assert "before mm" in stdout and "isam2" in stdout
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left
    refined = bop.read_results(out)
    assert len(refined) == N_FRAMES * N_OBJ  # every landmark in every frame
    # one time per image, the BOP19 rule (read_results checks it). Single views err ~60 mm in
    # depth (10 x 6 mm); the graph crosses 10 lines of sight that err ~6 mm across: require
    # less than 0.35 of the single-view error
    assert np.mean(_centre_errors(simdata, out)) < 0.35 * np.mean(_centre_errors(simdata, single))
    world = json.loads((tmp_path / "simslam_sim-test.world.json").read_text())
    scene = world["scenes"]["1"]
    assert scene["camera_source"] == "fk" and len(scene["cameras"]) == N_FRAMES
    assert sorted(o["n_obs"] for o in scene["objects"]) == [N_FRAMES] * N_OBJ
    jit = json.loads((tmp_path / "simslam_sim-test.jitter.json").read_text())
    assert len(jit["landmarks"]) == N_OBJ
    assert jit["summary"]["after"]["trans_mm"] < jit["summary"]["before"]["trans_mm"]
    assert "online" in jit["summary"]


def test_no_estimates_give_empty_outputs_not_an_error(simdata, tmp_path, monkeypatch, capsys):
    """A single-view run may keep no estimate (no valid axis): refining it is not an error."""
    empty = tmp_path / "none_sim-test.csv"
    bop.write_results(empty, [])
    out = tmp_path / "noneslam_sim-test.csv"
    code, _, err = _slam(monkeypatch, capsys, "refine", "--dataset", simdata, "--results", empty, "--out", out)
    assert code == 0, err
    assert bop.read_results(out) == []
    jit = json.loads(out.with_name(out.stem + ".jitter.json").read_text())
    assert jit["landmarks"] == [] and jit["summary"] == {}


def test_jitter_summary_counts_only_landmarks_seen_twice():
    from slam.refine import jitter_summary

    def row(n, t):
        return {"n_obs": n, "before": {"trans_mm": t, "rot_deg": 1.0}, "after": {"trans_mm": t / 2, "rot_deg": None}}

    # a single view has no spread (0 by construction): it must not pull the median down
    s = jitter_summary([row(1, 0.0), row(3, 4.0), row(5, 6.0)])
    assert s["landmarks"] == 2
    assert s["before"] == {"trans_mm": 5.0, "rot_deg": 1.0} and s["after"] == {"trans_mm": 2.5, "rot_deg": None}
    assert jitter_summary([row(1, 0.0)]) == {}


def test_refine_batch_robust_fixed_noise_from_scene_camera(simdata, tmp_path, monkeypatch, capsys):
    """Without scene_robot.json the cameras come from cam_R_w2c / cam_t_w2c."""
    data = tmp_path / "data"
    for p in simdata.rglob("*.json"):
        rel = p.relative_to(simdata)
        if p.name != "scene_robot.json":
            (data / rel).parent.mkdir(parents=True, exist_ok=True)
            (data / rel).write_bytes(p.read_bytes())
    (data / "sim_sim-test.csv").write_bytes((simdata / "sim_sim-test.csv").read_bytes())
    out = tmp_path / "b_sim-test.csv"
    code, _, err = _slam(monkeypatch, capsys, "refine", "--dataset", data, "--results", data / "sim_sim-test.csv",
                         "--out", out, "--mode", "batch", "--robust", "huber", "--camera-noise", "fixed:0.1,1.0",
                         "--quiet")
    assert code == 0, err
    world = json.loads((tmp_path / "b_sim-test.world.json").read_text())
    assert world["mode"] == "batch" and world["robust"] == "huber"
    assert world["scenes"]["1"]["camera_source"] == "scene_camera"
    assert len(bop.read_results(out)) == N_FRAMES * N_OBJ


def _one_line_error(code: int, err: str, *parts: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("slam: error: "), err
    for p in parts:
        assert p in lines[0], lines[0]


def test_bad_inputs_are_one_line_errors(simdata, tmp_path, monkeypatch, capsys):
    single = simdata / "sim_sim-test.csv"
    ests = bop.read_results(single)
    out = tmp_path / "r_sim-test.csv"

    def refine(results: Path, *extra: str) -> tuple[int, str, str]:
        return _slam(monkeypatch, capsys, "refine", "--dataset", simdata, "--results", results, "--out", out,
                     "--quiet", *extra)

    bad = tmp_path / "badobj_sim-test.csv"
    bop.write_results(bad, [replace(ests[0], obj_id=99), *ests[1:]])
    _one_line_error(*refine(bad)[::2], "badobj_sim-test.csv", "field 'row 1.obj_id'", "99")
    bop.write_results(bad, [*ests, replace(ests[0], im_id=999, time=ests[0].time)])
    _one_line_error(*refine(bad)[::2], "field 'row", ".im_id'", "image 999 has no camera pose")
    bop.write_results(bad, [replace(ests[0], scene_id=7)])
    _one_line_error(*refine(bad)[::2], "field 'row 1.scene_id'", "scene 7 not found")
    # a sidecar that belongs to other results
    bop.write_results(bad, ests[1:])
    _one_line_error(*refine(bad, "--uncertainty", str(bop.uncertainty_path(single)))[::2], "uncertainty.json")
    # the refined file name must follow METHOD_DATASET-SPLIT.csv
    code, _, err = _slam(monkeypatch, capsys, "refine", "--dataset", simdata, "--results", single,
                         "--out", tmp_path / "refined.csv", "--quiet")
    _one_line_error(code, err, "refined.csv", "file name")
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("objects: {trans_sigma_mm: 0}\n")
    _one_line_error(*refine(single, "--config", str(cfg))[::2], "bad.yaml", "field 'objects.trans_sigma_mm'")
    code, _, err = _slam(monkeypatch, capsys, "refine", "--dataset", simdata, "--split", "val", "--results", single,
                         "--out", out)
    _one_line_error(code, err, "split 'val' not found")
    code, _, err = refine(single, "--camera-noise", "fk:x")
    assert code == 2 and "--camera-noise" in err
    assert not out.exists()


def test_fk_cameras_of_a_datagen_scan_match_its_scene_camera(tmp_path):
    """The hand-eye convention of scene_robot.json (R_c2f, t_c2f: camera to flange) as
    datagen writes it: FK of the joints composed with it gives back the cameras that
    datagen writes to scene_camera.json."""
    from datagen.config import ScanConfig
    from datagen.scan import robot_scene, scan_from_config
    from slam.config import SlamConfig
    from slam.refine import scene_cameras

    scan = scan_from_config(np.random.default_rng(0), ScanConfig(hand_eye_rpy=(5.0, -3.0, 90.0)),
                            np.array([550.0, 0.0, 30.0]), 6)
    bop.write_scene_robot(tmp_path / "scene_robot.json", robot_scene(scan))
    cams, source = scene_cameras(tmp_path, SlamConfig())
    assert source == "fk" and sorted(cams) == list(range(6))
    for im, (R_w2c, t_w2c) in enumerate(scan.cameras):
        T_wc, cov = cams[im]
        np.testing.assert_allclose(T_wc[:3, :3].T, R_w2c, atol=1e-9)
        np.testing.assert_allclose(-T_wc[:3, :3].T @ T_wc[:3, 3], t_w2c, atol=1e-6)
        assert np.all(np.linalg.eigvalsh(cov) > 0)
