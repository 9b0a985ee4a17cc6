"""``evaluate`` and ``evaluate check`` as a user runs them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from evaluation import bop

BIN = Path(sys.executable).parent


def _check(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "evaluate"), "check", *args], capture_output=True, text=True, timeout=120)


def test_check_valid_results_with_sidecar(tmp_path, lmo_dev):
    gt = bop.read_scene_gt(lmo_dev / "test" / "000002" / "scene_gt.json")
    ests = [bop.Estimate(2, im, g.obj_id, 1.0, g.R, g.t, 0.5) for im in (3, 61) for g in gt[im]]
    res = tmp_path / "gt_lmo-test.csv"
    bop.write_results(res, ests)
    unc = [bop.Uncertainty(e.scene_id, e.im_id, e.obj_id, np.full(3, 0.2), np.ones(3, bool), 0.2 * 3 ** 0.5,
                           np.zeros((3, 14, 2))) for e in ests]
    bop.write_uncertainty(bop.uncertainty_path(res), res.name, unc)
    r = _check("--results", str(res), "--dataset", str(lmo_dev))
    assert r.returncode == 0, r.stderr
    assert f"{len(ests)} estimates in 2 images" in r.stdout and "sidecar" in r.stdout


def test_check_unknown_object_id_and_bad_rotation(tmp_path, lmo_dev):
    res = tmp_path / "x_lmo-test.csv"
    bop.write_results(res, [bop.Estimate(2, 3, 2, 1.0, np.eye(3), np.zeros(3), 0.1)])
    r = _check("--results", str(res), "--dataset", str(lmo_dev))
    assert r.returncode == 2 and "field 'row 1.obj_id': unknown object id 2" in r.stderr
    res.write_text("scene_id,im_id,obj_id,score,R,t,time\n2,3,1,1.0,1 0 0 0 1 0 0 0 3,0 0 0,0.1\n")
    r = _check("--results", str(res))
    assert r.returncode == 2 and "field 'line 2.R': not a rotation matrix" in r.stderr
    assert r.stderr.count("\n") == 1


def test_evaluate_cleans_a_killed_runs_temporaries_and_logs_progress(tmp_path, lmo_dev):
    from evaluation.gt_results import gt_estimates

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "e"
    (out / "errors").mkdir(parents=True)
    stale = [out / f".scores.tmp{dead.pid}.json", out / "errors" / f".mspd_000002.tmp{dead.pid}.json"]
    for p in stale:
        p.write_text("{")
    res = tmp_path / "gt_lmo-test.csv"
    bop.write_results(res, gt_estimates(lmo_dev, "test"))
    r = subprocess.run([str(BIN / "evaluate"), "--metric", "mspd", "--dataset", str(lmo_dev), "--results", str(res),
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert not any(p.exists() for p in stale)
    assert "scenes 1/1 (100%)" in r.stdout  # stdout is a pipe: plain progress lines (one scene)
