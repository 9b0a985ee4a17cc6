"""``model train`` and ``model predict`` run as a user runs them (tiny config, 1-2 epochs):
run folder, resume after an interruption, results readable by evaluation, clear errors."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from evaluation.bop import read_results, read_uncertainty, uncertainty_path
from model import train as T
from model.config import load_config
from tests.cli import run

from .conftest import OBJ_IDS, REPO

TINY = REPO / "configs" / "model" / "tiny.yaml"
IDS = ",".join(map(str, OBJ_IDS))


def _cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = run("model", *args)
    if check:
        assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def run_dir(crop_set, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("model-run") / "run"
    _cli("train", "--dataset", str(crop_set), "--obj-ids", IDS, "--config", str(TINY), "--epochs", "1",
         "--run", str(out))
    return out


def test_train_writes_a_complete_run_folder(run_dir):
    for o in OBJ_IDS:
        d = T.object_dir(run_dir, o)
        assert (d / "model.pt").is_file() and (d / "last.pt").is_file()
        assert len((d / "log.csv").read_text().splitlines()) == 2  # header + 1 epoch
    assert (run_dir / "segnet" / "model.pt").is_file()
    assert not list(run_dir.rglob("*.tmp*"))


def test_train_refuses_to_overwrite_and_resume_skips_complete_objects(crop_set, run_dir):
    r = _cli("train", "--dataset", str(crop_set), "--obj-ids", IDS, "--config", str(TINY), "--epochs", "1",
             "--run", str(run_dir), check=False)
    assert r.returncode == 2 and "--resume" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    before = (T.object_dir(run_dir, OBJ_IDS[0]) / "model.pt").stat().st_mtime_ns
    _cli("train", "--dataset", str(crop_set), "--obj-ids", IDS, "--config", str(TINY), "--epochs", "1",
         "--run", str(run_dir), "--resume")
    assert (T.object_dir(run_dir, OBJ_IDS[0]) / "model.pt").stat().st_mtime_ns == before


def test_interrupted_training_resumes_to_the_same_weights(crop_set, tmp_path):
    cfg = load_config(TINY, **{"train.epochs": 2, "seg.enabled": False, "train.max_samples": 6})
    dev = torch.device("cpu")

    class Stop(Exception):
        pass

    def stop_in_epoch_1(task, done, total, m):
        if done > total // 2:
            raise Stop

    straight, broken = tmp_path / "a", tmp_path / "b"
    for folder in (straight, broken):
        T.init_run(folder, crop_set, "train_pbr", [10], cfg, resume=False)
    T.train_object(crop_set, "train_pbr", 10, cfg, straight, dev)
    with pytest.raises(Stop):
        T.train_object(crop_set, "train_pbr", 10, cfg, broken, dev, progress=stop_in_epoch_1)
    assert (T.object_dir(broken, 10) / "last.pt").is_file() and not (T.object_dir(broken, 10) / "model.pt").exists()
    T.train_object(crop_set, "train_pbr", 10, cfg, broken, dev)
    a = T.load_checkpoint(T.object_dir(straight, 10) / "model.pt")["model"]
    b = T.load_checkpoint(T.object_dir(broken, 10) / "model.pt")["model"]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-5), k


def test_a_time_budget_ends_training_annealed_and_a_resume_trains_no_further(crop_set, tmp_path):
    budget_s = 3.0
    cfg = load_config(TINY, **{"train.epochs": 2000, "seg.enabled": False, "train.max_samples": 6,
                               "train.lr_schedule": "cosine", "train.max_minutes": budget_s / 60})
    dev = torch.device("cpu")
    T.init_run(tmp_path, crop_set, "train_pbr", [10], cfg, resume=False)
    d = T.object_dir(tmp_path, 10)
    T.train_object(crop_set, "train_pbr", 10, cfg, tmp_path, dev)
    log = T._read_log(d / "log.csv")
    final = T.load_checkpoint(d / "model.pt")
    assert sum(r["seconds"] for r in log) >= budget_s and len(log) < cfg.train.epochs
    assert final["epochs"] == len(log) and final["steps"] == sum(r["steps"] for r in log)
    # the schedule ran over the time: the last step is past half the budget (a tiny step takes
    # well under 1.5 s), so its cosine learning rate is below half the initial one
    last = T.load_checkpoint(d / "last.pt")
    assert last["opt_g"]["param_groups"][0]["lr"] < 0.5 * cfg.train.lr
    # a killed run whose budget was spent resumes straight to the final weights
    (d / "model.pt").unlink()
    T.train_object(crop_set, "train_pbr", 10, cfg, tmp_path, dev)
    assert T._read_log(d / "log.csv") == log
    again = T.load_checkpoint(d / "model.pt")["model"]
    for k, v in last["model"].items():
        assert torch.equal(v, again[k]), k


def test_starts_keep_the_seed_with_the_lowest_keypoint_error_and_continue_it(crop_set, tmp_path):
    """Two starts of half the schedule each: the chosen one is the lowest-scoring seed, and
    continuing it gives the weights of a plain run with that seed (a start is the first part
    of the same schedule, and a resume reproduces a straight run)."""
    over = {"train.epochs": 2, "seg.enabled": False, "train.max_samples": 6}
    cfg = load_config(TINY, **over, **{"train.starts": 2, "train.start_fraction": 0.5})
    dev = torch.device("cpu")
    T.init_run(tmp_path / "s", crop_set, "train_pbr", [10], cfg, resume=False)
    T.train_object(crop_set, "train_pbr", 10, cfg, tmp_path / "s", dev)
    d = T.object_dir(tmp_path / "s", 10)
    info = json.loads((d / "starts.json").read_text())
    scores = {r["seed"]: r["kp_err_px"] for r in info["starts"]}
    assert sorted(scores) == [0, 1] and info["chosen"] == min(scores, key=scores.get)
    assert all(r["steps"] > 0 for r in info["starts"])
    assert not list(d.glob("start_*"))
    log = T._read_log(d / "log.csv")
    assert len(log) == 2  # the start's epoch, carried over, and the continued one
    assert np.mean([log[0][f"kp_err_{a}"] for a in "xyz"]) == pytest.approx(scores[info["chosen"]])
    final = T.load_checkpoint(d / "model.pt")
    assert final["seed"] == info["chosen"]
    plain = load_config(TINY, **over, **{"train.seed": info["chosen"]})
    T.init_run(tmp_path / "p", crop_set, "train_pbr", [10], plain, resume=False)
    T.train_object(crop_set, "train_pbr", 10, plain, tmp_path / "p", dev)
    ref = T.load_checkpoint(T.object_dir(tmp_path / "p", 10) / "model.pt")["model"]
    for k, v in ref.items():
        assert torch.allclose(v.float(), final["model"][k].float(), atol=1e-5), k


def _write_all_targets(dataset: Path, split: str, path: Path) -> None:
    """Every annotated instance of a split as a BOP19 target."""
    from evaluation.bop import Target, list_scenes, read_scene_gt, scene_dir, write_targets

    targets = []
    for sid in list_scenes(dataset, split):
        for im, gts in read_scene_gt(scene_dir(dataset, split, sid) / "scene_gt.json").items():
            for o in sorted({g.obj_id for g in gts}):
                targets.append(Target(sid, im, o, sum(g.obj_id == o for g in gts)))
    write_targets(path, targets)


@pytest.mark.parametrize("mode", ["gt", "segnet", "gt-icp"])
def test_predict_writes_results_and_uncertainty_that_evaluation_reads(crop_set, run_dir, tmp_path, mode):
    out = tmp_path / "prima6d_tiny-train.csv"
    det = mode.split("-")[0]
    extra = ["--icp"] if mode.endswith("icp") else []
    # a tiny run is inaccurate: accept every axis so that estimates exist to check
    r = _cli("predict", "--dataset", str(crop_set), "--split", "train_pbr", "--run", str(run_dir),
             "--out", str(out), "--detections", det, "--sigma-o", "1e9", "--sigma-icp", "1e9", *extra)
    ests = read_results(out)
    unc = read_uncertainty(uncertainty_path(out), ests)
    if det == "gt":
        assert len(ests) > 0
    assert all(e.obj_id in OBJ_IDS for e in ests)
    for e, u in zip(ests, unc, strict=True):
        assert np.all(u.valid_axes) and u.sigma_valid_norm == pytest.approx(np.linalg.norm(u.sigma))
        assert 0 < e.score <= 1 and e.time > 0
    # the sidecar marks the poses ICP refined: as many as predict reports, none without --icp
    n_icp = int(re.search(r"\((\d+) refined by ICP\)", r.stdout).group(1)) if extra else 0
    assert sum(u.depth_refined for u in unc) == n_icp
    times = {}
    for e in ests:
        times.setdefault((e.scene_id, e.im_id), set()).add(e.time)
    assert all(len(v) == 1 for v in times.values())
    assert "crops/s" in r.stdout
    targets = tmp_path / "targets.json"
    _write_all_targets(crop_set, "train_pbr", targets)
    ev = run("evaluate", "--metric", "mssd", "--dataset", crop_set, "--split", "train_pbr", "--results", out,
             "--targets", targets, "--out", tmp_path / "eval")
    assert ev.returncode == 0, ev.stderr


def test_predict_errors_are_one_line(crop_set, tmp_path):
    r = _cli("predict", "--dataset", str(crop_set), "--split", "train_pbr", "--run", str(tmp_path / "none"),
             "--out", str(tmp_path / "x_y-z.csv"), "--detections", "gt", check=False)
    assert r.returncode == 2 and "run.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _cli("predict", "--dataset", str(crop_set), "--split", "train_pbr", "--run", str(tmp_path / "none"),
             "--out", str(tmp_path / "x_y-z.csv"), "--fit", "depth", check=False)
    assert r.returncode == 2 and "--fit" in r.stderr and "'depth'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("train", "--dataset", str(crop_set), "--obj-ids", "77", "--config", str(TINY), "--run",
             str(tmp_path / "r"), check=False)
    assert r.returncode == 2 and "77" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_torchrun_trains_with_distributed_data_parallel(crop_set, tmp_path):
    """Two CPU processes (gloo): each takes half of every batch; rank 0 writes the run."""
    out = tmp_path / "ddp"
    r = run("torchrun", "--standalone", "--nproc_per_node", "2", "-m", "model.cli", "train", "--dataset", crop_set,
            "--obj-ids", "10", "--config", TINY, "--epochs", "1", "--no-segnet", "--run-dir", out)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (T.object_dir(out, 10) / "model.pt").is_file()
    assert r.stdout.count("trained objects") == 1  # only rank 0 reports
