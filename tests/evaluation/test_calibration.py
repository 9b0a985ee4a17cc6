"""Uncertainty-vs-error calibration: keypoint errors, Spearman, sparsification (expected
values derived by hand), the sigma_o sweep and the driver on a synthetic dataset."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from evaluation import bop
from evaluation import calibration as C
from evaluation.bop import Estimate, GtPose, Target, Uncertainty
from evaluation.geometry.symmetry import symmetry_transforms
from evaluation.geometry.transforms import axis_angle_to_matrix

K = np.array([[500.0, 0, 320.0], [0, 500.0, 240.0], [0, 0, 1]])
EXT = (100.0, 80.0, 60.0)
DIAM = math.sqrt(sum(e * e for e in EXT))


def _rot(axis, angle):
    return axis_angle_to_matrix(np.array(axis, float), np.array([angle]))[0]


R0, T0 = _rot([0.3, -1.0, 0.4], 0.8), np.array([30.0, -20.0, 600.0])


# --- keypoint errors ---------------------------------------------------------------------


def test_keypoint_error_of_a_constant_offset():
    kp = C.gt_keypoints(R0, T0, K, DIAM)[0]
    kp[1] += [3.0, 4.0]  # y axis only: every keypoint 5 px off
    err = C.keypoint_errors(kp, R0, T0, K, DIAM)
    assert err == pytest.approx([0.0, 5.0, 0.0], abs=1e-9)


def test_symmetric_object_is_not_penalised():
    S = np.diag([-1.0, -1.0, 1.0, 1.0])  # 180 degrees about z
    info = bop.ModelInfo(DIAM, np.zeros(3), np.array(EXT), symmetries_discrete=S[None])
    sym_R, sym_t = symmetry_transforms(info)
    kp = C.gt_keypoints(R0 @ S[:3, :3], R0 @ S[:3, 3] + T0, K, DIAM)[0]  # GT pose composed with S
    assert C.keypoint_errors(kp, R0, T0, K, DIAM, sym_R, sym_t) == pytest.approx(np.zeros(3), abs=1e-9)
    assert C.keypoint_errors(kp, R0, T0, K, DIAM, sym_R, sym_t, joint=True) == pytest.approx(np.zeros(3), abs=1e-9)
    assert np.all(C.keypoint_errors(kp, R0, T0, K, DIAM) > 1.0)  # without the symmetry: flipped keypoints


def test_gt_instance_with_the_smallest_mssd():
    pts = trimesh.creation.box(extents=EXT).vertices
    gts = [(R0, T0), (R0, T0 + [200.0, 0, 0])]
    eye_R, eye_t = np.eye(3)[None], np.zeros((1, 3))
    assert C.match_gt(R0, T0 + [190.0, 0, 0], gts, pts, eye_R, eye_t) == 1
    assert C.match_gt(R0, T0 + [10.0, 0, 0], gts, pts, eye_R, eye_t) == 0


# --- Spearman ----------------------------------------------------------------------------


def test_spearman_monotone_and_anti_monotone():
    x = np.array([0.1, 0.5, 0.2, 0.9, 0.3])
    c = C.spearman(x, x ** 3 + 7)
    assert c.rho == pytest.approx(1.0) and c.n == 5 and 0 <= c.p_value < 0.05
    assert C.spearman(x, np.exp(-x)).rho == pytest.approx(-1.0)


def test_spearman_is_nan_safe():
    x = np.array([0.1, np.nan, 0.2, 0.3, np.inf, 0.4])
    y = np.array([1.0, 2.0, np.nan, 3.0, 4.0, 5.0])
    c = C.spearman(x, y)  # finite pairs: (0.1, 1), (0.3, 3), (0.4, 5)
    assert c.n == 3 and c.rho == pytest.approx(1.0)
    assert C.spearman([1.0, 2.0], [3.0, 4.0]) is None
    assert C.spearman([1.0, np.nan, 2.0], [3.0, 4.0, 5.0]) is None
    assert C.spearman([1.0, 1.0, 1.0, 1.0], [1.0, 2.0, 3.0, 4.0]) is None  # rho undefined


# --- sparsification ----------------------------------------------------------------------


def test_sparsification_ordered_like_the_error_is_the_oracle():
    err = np.array([3.0, 0.5, 7.0, 2.0, 9.0, 1.0, 4.0])
    sp = C.sparsification(2.0 * err + 1.0, err)
    assert sp.fractions == pytest.approx(np.arange(50) * 0.02)
    assert sp.curve == pytest.approx(sp.oracle) and sp.ause == pytest.approx(0.0, abs=1e-12)
    assert sp.curve[0] == pytest.approx(1.0) and sp.n == 7


def _by_k(values, fractions, n):
    """Curve values per number removed k = floor(f n), the rule of the definition."""
    return np.array(values)[np.floor(np.asarray(fractions) * n + 1e-9).astype(int)]


def test_sparsification_four_estimates_by_hand():
    err = np.array([1.0, 2.0, 3.0, 4.0])  # mean 2.5
    unc = np.array([0.3, 0.1, 0.4, 0.2])  # removal order: 3, 1, 4, then 2 remains
    sp = C.sparsification(unc, err)
    curve = [1.0, (1 + 4 + 2) / 3 / 2.5, (4 + 2) / 2 / 2.5, 2 / 2.5]
    oracle = [1.0, (1 + 2 + 3) / 3 / 2.5, (1 + 2) / 2 / 2.5, 1 / 2.5]
    assert sp.curve == pytest.approx(_by_k(curve, sp.fractions, 4))
    assert sp.oracle == pytest.approx(_by_k(oracle, sp.fractions, 4))
    assert sp.curve[12] == pytest.approx(1.0) and sp.curve[13] == pytest.approx(7 / 7.5)  # f = 0.24, 0.26


def test_sparsification_reversed_order_has_positive_ause():
    """Uncertainty reversed: curve - oracle is 0, 0.4, 0.8, 1.2 on f in [0, .24], [.26, .48],
    [.5, .74], [.76, .98]; trapezoids: 0.4*.22 + 0.8*.24 + 1.2*.22 + .02*(.2 + .6 + 1.0) = 0.58."""
    err = np.array([1.0, 2.0, 3.0, 4.0])
    sp = C.sparsification(err[::-1].copy(), err)
    assert sp.ause == pytest.approx(0.58)
    assert sp.curve[-1] == pytest.approx(4 / 2.5) and sp.oracle[-1] == pytest.approx(1 / 2.5)


def test_sparsification_ties_and_infinite_uncertainty():
    err = np.array([1.0, 2.0, 3.0, 4.0])
    tied = C.sparsification(np.ones(4), err)  # ties: removed in input order
    assert tied.curve[13] == pytest.approx(3.0 / 2.5) and tied.curve[25] == pytest.approx(3.5 / 2.5)
    inf_first = C.sparsification(np.array([0.1, np.inf, 0.2, 0.3]), err)  # inf = most uncertain
    assert inf_first.curve[13] == pytest.approx((1 + 3 + 4) / 3 / 2.5)
    assert C.sparsification(np.array([np.nan]), np.array([1.0])) is None


# --- synthetic dataset: sweep and driver ------------------------------------------------------

SHIFT = np.array([0.9 * DIAM, 0.0, 0.0])  # wrong pose of the corrupted axes: 0.9 d sideways
POSES = [(_rot([0.3, -1.0, 0.4], 0.8), np.array([30.0, -20.0, 600.0])),
         (_rot([1.0, 0.2, 0.0], 2.1), np.array([-40.0, 10.0, 650.0])),
         (_rot([0.0, 0.5, 1.0], -1.2), np.array([10.0, 30.0, 550.0])),
         (_rot([0.7, 0.7, 0.1], 0.4), np.array([0.0, 0.0, 700.0]))]
GOOD = [0, 1, 2, 0]  # the one exact axis (sigma 0.1) of each image; the others have sigma 0.5


def _dataset(root: Path) -> Path:
    box = trimesh.creation.box(extents=EXT)
    bop.save_model(bop.model_path(root / "models", 1), box.vertices, box.faces)
    bop.write_models_info(root / "models" / "models_info.json", {1: bop.compute_model_info(box.vertices)})
    bop.write_camera_json(root / "camera.json", bop.DatasetCamera(640, 480, K))
    sdir = bop.scene_dir(root, "test", 1)
    bop.write_scene_gt(sdir / "scene_gt.json", {im: [GtPose(1, R, t)] for im, (R, t) in enumerate(POSES)})
    bop.write_scene_camera(sdir / "scene_camera.json", {im: bop.CameraInfo(K, 1.0) for im in range(len(POSES))})
    bop.write_targets(bop.targets_path(root, "test"), [Target(1, im, 1, 1) for im in range(len(POSES))])
    return root


def _estimates() -> tuple[list[Estimate], list[Uncertainty]]:
    """Keypoints exact on the good axis; the two others are the projections of a pose
    0.9 d away (consistent with each other, so they outvote the good axis in PnP)."""
    diam = bop.compute_model_info(trimesh.creation.box(extents=EXT).vertices).diameter
    ests, unc = [], []
    for im, ((R, t), a) in enumerate(zip(POSES, GOOD)):
        kp = C.gt_keypoints(R, t + SHIFT, K, diam)[0]
        kp[a] = C.gt_keypoints(R, t, K, diam)[0, a]
        sigma = np.full(3, 0.5)
        sigma[a] = 0.1
        ests.append(Estimate(1, im, 1, 1.0, R, t, 0.1))
        unc.append(Uncertainty(1, im, 1, sigma, sigma < 0.4, 0.1, kp))
    return ests, unc


def test_default_sigma_o_values():
    assert C.SIGMA_O_VALUES.tolist() == [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6]


def test_sigma_o_sweep_drops_the_bad_axes(tmp_path):
    ds = _dataset(tmp_path / "ds")
    ests, unc = _estimates()
    sweep = C.sigma_o_sweep(ds, ests, unc, sigma_o_values=[0.05, 0.4, 0.6])
    low, mid, high = sweep
    assert low.n_kept == 0 and low.n_no_valid_axis == 4 and low.scores["bop19_average_recall_mssd"] == 0.0
    assert low.ar == 0.0
    assert mid.n_kept == 4 and mid.scores["bop19_average_recall_mssd"] == 1.0
    assert mid.scores["bop19_average_recall_mspd"] == 1.0 and mid.ar == 1.0
    assert high.n_kept + high.n_pnp_failed == 4
    assert high.scores["bop19_average_recall_mssd"] < 1.0


def _write(tmp_path: Path, ests, unc) -> Path:
    res = tmp_path / "prima_synth-test.csv"
    bop.write_results(res, ests)
    bop.write_uncertainty(bop.uncertainty_path(res), res.name, unc)
    return res


def test_analyze_writes_json_and_plots(tmp_path):
    ds = _dataset(tmp_path / "ds")
    ests, unc = _estimates()
    res = _write(tmp_path, ests, unc)
    out = tmp_path / "out"
    rep = C.analyze(ds, res, out_dir=out, sigma_o_values=[0.4, 0.6])
    assert rep.n_estimates == rep.n_matched == 4
    for r, a in zip(rep.estimates, GOOD):  # estimates at the GT pose; keypoints exact on the good axis
        assert r.add_error_mm == pytest.approx(0.0, abs=1e-6) and not r.add_s
        assert r.keypoint_error_px[a] == pytest.approx(0.0, abs=1e-3)
        assert min(np.delete(r.keypoint_error_px, a)) > 10.0
    # per axis: sigma 0.1 <-> error 0, sigma 0.5 <-> error > 0: positively rank-correlated
    assert all(c is not None and c.rho > 0 for c in rep.spearman_keypoint)
    assert rep.spearman_add is None  # all ||sigma_valid|| equal: undefined
    assert [p.sigma_o for p in rep.sweep] == [0.4, 0.6] and rep.sweep[0].ar == 1.0
    data = json.loads((out / "calibration.json").read_text())
    assert data["n_matched"] == 4 and len(data["estimates"]) == 4 and len(data["sweep"]) == 2
    assert data["sparsification_add"]["ause"] == pytest.approx(rep.sparsification_add.ause)
    assert sorted(data["plots"]) == sorted(C.PLOTS)
    for name in C.PLOTS:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_analyze_bad_inputs(tmp_path):
    ds = _dataset(tmp_path / "ds")
    ests, unc = _estimates()
    res = _write(tmp_path, ests, unc[:3])
    with pytest.raises(bop.FormatError, match="3 rows for 4 estimates"):
        C.analyze(ds, res, out_dir=tmp_path / "o", sigma_o_values=[0.4])
    swapped = [unc[1], unc[0], *unc[2:]]
    res = _write(tmp_path, ests, swapped)
    with pytest.raises(bop.FormatError, match=r"estimates\[0\].*differ from results row 0"):
        C.analyze(ds, res, out_dir=tmp_path / "o", sigma_o_values=[0.4])
    ghost = Estimate(1, 9, 1, 1.0, ests[0].R, ests[0].t, 0.1)
    with pytest.raises(bop.FormatError, match="estimate 4 .*image 9.*no ground truth") as ei:
        C.analyze(ds, [*ests, ghost], [*unc, dataclasses.replace(unc[0], im_id=9)],
                  out_dir=tmp_path / "o", sigma_o_values=[0.4])
    assert "\n" not in str(ei.value)
    assert not (tmp_path / "o" / "calibration.json").exists()


def test_cli_calibration(tmp_path):
    import subprocess
    import sys

    ds = _dataset(tmp_path / "ds")
    ests, unc = _estimates()
    res = _write(tmp_path, ests, unc)
    r = subprocess.run([str(Path(sys.executable).parent / "evaluate"), "calibration", "--dataset", str(ds),
                        "--results", str(res), "--out", str(tmp_path / "cal")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "sigma_x vs keypoint error: Spearman" in r.stdout and "best sigma_o" in r.stdout
    data = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert len(data["sweep"]) == len(C.SIGMA_O_VALUES)
