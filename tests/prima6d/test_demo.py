"""``prima6d demo`` at its smallest scale (configs/demo/quick.yaml), run as a user runs it:
every stage, one output folder, the table, and a second run that reuses everything."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from evaluation.bop import read_results
from prima6d.config import load_config
from prima6d.demo import CALIBRATION_SPLIT, COLUMNS, FULL, ROWS, plan, result_path
from tests.cli import run

REPO = Path(__file__).resolve().parents[2]
QUICK = REPO / "configs" / "demo" / "quick.yaml"


@pytest.fixture(scope="module")
def partial_then_full(tmp_path_factory) -> tuple[Path, dict, str]:
    """``--only render,scan`` first (a run stopped after two stages), then the whole demo."""
    out = tmp_path_factory.mktemp("demo") / "out"
    r = run("prima6d", "demo", "--config", str(QUICK), "--out", str(out), "--only", "render,scan", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    partial = json.loads((out / "stages.json").read_text())
    r = run("prima6d", "demo", "--config", str(QUICK), "--out", str(out), timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, partial, r.stdout


@pytest.fixture(scope="module")
def demo_run(partial_then_full) -> tuple[Path, str]:
    out, _, stdout = partial_then_full
    return out, stdout


def test_a_run_continues_after_the_stages_an_earlier_run_finished(partial_then_full):
    _out, partial, stdout = partial_then_full
    assert list(partial) == ["render", "scan"]
    assert stdout.count("done in an earlier run") == 2
    assert "training images (datagen render): done in an earlier run" in stdout


def test_every_stage_runs_and_leaves_its_outputs_in_one_folder(demo_run):
    out, stdout = demo_run
    stages = plan(load_config(QUICK), out)
    done = json.loads((out / "stages.json").read_text())
    assert list(done) == [s.name for s in stages]
    for s in stages[2:]:  # render and scan ran in the first call
        assert f"] {s.title}\n  $ " in stdout  # progress: each stage announced with its command
        for p in s.outputs:
            assert p.exists() and p.resolve().is_relative_to(out.resolve()), p
    assert (out / "run" / "obj_000010" / "model.pt").is_file()
    assert sorted(p.name for p in (out / "eval" / "calibration").glob("*.png"))
    # the labels picture: RGB | depth | masks | x | y | z primitives, each at the image size
    fig = np.asarray(Image.open(out / "plots" / "scan_labels.png"))
    cfg = load_config(QUICK)
    assert fig.shape == (cfg.height, 6 * cfg.width, 3)
    assert fig[:, 3 * cfg.width:4 * cfg.width, 0].max() == 255  # a red x bar is drawn


def test_the_table_reports_the_scores_of_each_result_file(demo_run):
    out, stdout = demo_run
    rep = json.loads((out / "report.json").read_text())
    assert [(r["method"], r["measurements"], r["optimization"]) for r in rep["rows"]] == list(ROWS)
    for row in rep["rows"]:
        scores = json.loads((out / "eval" / row["method"] / "scores.json").read_text())
        n = len(read_results(result_path(out, row["method"])))
        assert row["estimates"] == scores["estimates_count"] == n
        for key, _ in COLUMNS:
            assert row[key] == scores[key] and 0.0 <= row[key] <= 1.0
        # BOP19: AR is the mean of the three recalls
        ar3 = (row["bop19_average_recall_vsd"] + row["bop19_average_recall_mssd"]
               + row["bop19_average_recall_mspd"]) / 3
        assert math.isclose(row["bop19_average_recall"], ar3, abs_tol=1e-9)
    md = (out / "report.md").read_text()
    for _, h in COLUMNS:
        assert h in md and h in stdout
    assert "training images" in md and "epochs" in md  # the scale beside the numbers
    # per object: each result file's AR as evaluate scored it, the every-axis run included
    # (sigma_o is finite in quick.yaml), and rho of sigma against keypoint error per axis
    assert [o["obj_id"] for o in rep["objects"]] == load_config(QUICK).objects
    methods = [m for m, _, _ in ROWS] + [FULL]
    for o in rep["objects"]:
        assert sorted(o["ar"]) == sorted(methods) and len(o["rho"]) == 3
        for m in methods:
            per = json.loads((out / "eval" / m / "scores.json").read_text())["per_object"]
            assert o["ar"][m] == per.get(str(o["obj_id"]), {}).get("bop19_average_recall")
        assert all(r is None or -1.0 <= r <= 1.0 for r in o["rho"])
    assert "AR RGB every axis" in md and "rho(sigma, kp error)" in md


def test_held_out_images_choose_sigma_o_at_training(demo_run):
    """quick.yaml's calibration section: one scene of 2 images in val_pbr, rendered before
    training and apart from the training split, on at most 8 of whose instances ``model
    train`` calibrates sigma_o: the threshold in each model.pt is the one chosen there."""
    import torch

    out, _ = demo_run
    cfg = load_config(QUICK)
    stages = plan(cfg, out)
    names = [s.name for s in stages]
    assert names.index("render") < names.index("render-calibration") < names.index("train")
    train = stages[names.index("train")].argv
    assert "train.calibrate_split=val_pbr" in train and "train.calibrate=8" in train
    val = out / "builtin" / CALIBRATION_SPLIT
    assert sorted(p.name for p in val.iterdir()) == ["000000"]
    assert len(list((val / "000000" / "rgb").iterdir())) == 2
    for o in cfg.objects:
        odir = out / "run" / f"obj_{o:06d}"
        cal = json.loads((odir / "calibration.json").read_text())
        assert cal["split"] == CALIBRATION_SPLIT and cal["source"] == "dataset" and 1 <= cal["n"] <= 8
        stored = torch.load(odir / "model.pt", map_location="cpu", weights_only=False)["sigma_o"]
        assert stored == cal["sigma_o"] or (cal["sigma_o"] is None and math.isinf(stored))
    # without the section the model config says where sigma_o is calibrated: no val_pbr render
    bare = plan(load_config(QUICK, **{"calibration.scenes": 0}), out)
    assert "render-calibration" not in [s.name for s in bare]
    assert not any("train.calibrate_split" in a for s in bare for a in s.argv)


def test_a_second_run_reuses_every_stage(demo_run):
    out, _ = demo_run
    before = {p: p.stat().st_mtime_ns for p in (out / "results").iterdir()}
    r = run("prima6d", "demo", "--config", str(QUICK), "--out", str(out), timeout=600)
    assert r.returncode == 0, r.stderr
    n = len(plan(load_config(QUICK), out))
    assert r.stdout.count("done in an earlier run") == n
    assert {p: p.stat().st_mtime_ns for p in (out / "results").iterdir()} == before


def test_another_config_in_the_same_folder_is_refused_in_one_line(demo_run):
    out, _ = demo_run
    r = run("prima6d", "demo", "--config", str(QUICK), "--out", str(out), "--set", "scans.frames=5")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "demo.json" in r.stderr and "scans" in r.stderr


def test_a_bad_config_field_is_one_line_naming_it(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("objects: [10]\nmodel: {sigma_o: -1}\n")
    r = run("prima6d", "demo", "--config", str(cfg), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "sigma_o" in r.stderr and str(cfg) in r.stderr
    assert not (tmp_path / "o").exists()


def test_calibrated_sigma_o_adds_an_every_axis_run_that_calibration_reads(tmp_path):
    """sigma_o null (configs/demo/default.yaml): the RGB views keep the valid axes at the
    thresholds stored with the weights (no --sigma-o), an every-axis run (--sigma-o inf)
    is made and scored beside them, and evaluate calibration reads it; with sigma_o inf
    (every axis already) neither extra stage exists."""
    cfg = load_config(REPO / "configs" / "demo" / "default.yaml")
    assert cfg.model.sigma_o is None
    st = {s.name: s for s in plan(cfg, tmp_path)}
    assert "--sigma-o" not in st["predict-prima6drgb"].argv
    full = st[f"predict-{FULL}"].argv
    assert full[full.index("--sigma-o") + 1] == "inf" and "--icp" not in full
    assert f"evaluate-{FULL}" in st
    assert str(result_path(tmp_path, FULL)) in st["calibration"].argv
    inf = plan(load_config(REPO / "configs" / "demo" / "default.yaml", **{"model.sigma_o": math.inf}), tmp_path)
    names = [s.name for s in inf]
    assert f"predict-{FULL}" not in names and f"evaluate-{FULL}" not in names
    assert str(result_path(tmp_path, "prima6drgb")) in {a for s in inf if s.name == "calibration" for a in s.argv}


def test_a_terminated_demo_ends_its_running_stage(tmp_path):
    """SIGTERM to the demo's process (kill, pkill) must not leave the stage's process
    running: the stage here sleeps for a minute, and both are gone within seconds."""
    import os
    import signal
    import subprocess
    import sys
    import time

    pidfile = tmp_path / "stage.pid"
    stage = f"import os, time; open({str(pidfile)!r}, 'w').write(str(os.getpid())); time.sleep(60)"
    parent = subprocess.Popen([sys.executable, "-c", (
        "import sys; from prima6d.demo import Stage, execute; "
        f"execute(Stage('sleep', 'a long stage', (sys.executable, '-c', {stage!r}), ()))")])
    deadline = time.monotonic() + 30
    while not (pidfile.exists() and pidfile.read_text()) and time.monotonic() < deadline:
        time.sleep(0.05)
    child = int(pidfile.read_text())
    parent.send_signal(signal.SIGTERM)
    assert parent.wait(timeout=40) == 128 + signal.SIGTERM
    with pytest.raises(ProcessLookupError):
        os.kill(child, 0)


def test_model_overrides_reach_training_and_the_pose_fit_reaches_every_prediction(tmp_path):
    cfg = load_config(QUICK, **{"model.set": ["train.sigma_fit.crops=64", "train.lr=0.01"], "model.fit": "pnp"})
    st = {s.name: s for s in plan(cfg, tmp_path)}
    argv = list(st["train"].argv)
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    # model.set in its order, then the calibration section's held-out split (quick.yaml has one)
    assert sets == ["train.sigma_fit.crops=64", "train.lr=0.01", "train.calibrate_on=dataset",
                    "train.calibrate_split=val_pbr", "train.calibrate=8"]
    predicts = [s for name, s in st.items() if name.startswith("predict-")]
    assert predicts and all(s.argv[s.argv.index("--fit") + 1] == "pnp" for s in predicts)


def test_the_paper_benchmark_plans_the_demos_stages(tmp_path):
    """benchmarks/paper/cpu.yaml is the demo's config, so ``run.py --out out/demo`` reuses a
    finished ``make demo``: both plan the same commands in the same folder."""
    demo = plan(load_config(REPO / "configs" / "demo" / "default.yaml"), tmp_path)
    paper = plan(load_config(REPO / "benchmarks" / "paper" / "cpu.yaml"), tmp_path)
    assert [(s.name, s.argv) for s in paper] == [(s.name, s.argv) for s in demo]
