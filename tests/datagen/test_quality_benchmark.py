"""benchmarks/datagen_quality.py: its frontier arithmetic on hand-made points, and the
one-line refusal of a cached reference of another image size."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks.datagen_quality import frontier, noise_corrected, time_for

REPO = Path(__file__).resolve().parents[2]


def test_frontier_keeps_only_points_no_faster_point_beats():
    pts = [(2.0, 30.0, "b"), (1.0, 25.0, "a"), (3.0, 29.0, "dominated"), (4.0, 35.0, "c"), (1.5, 20.0, "slow-bad")]
    assert [p[2] for p in frontier(pts)] == ["a", "b", "c"]


def test_time_for_interpolates_log_linearly_between_frontier_points():
    front = [(1.0, 20.0, "a"), (4.0, 30.0, "b")]
    # halfway in dB is the geometric mean in seconds: sqrt(1 * 4) = 2
    assert time_for(front, 25.0) == pytest.approx(2.0)
    assert time_for(front, 15.0) == 1.0  # the fastest point already reaches it
    assert time_for(front, 30.5) is None  # never reached


def test_reference_noise_is_subtracted_from_the_mse():
    # halves 40 dB apart: MSE between them 1e-4 (of 255^2), the reference's own MSE 2.5e-5; an
    # image at MSE 5e-5 against it (43.01 dB) has 2.5e-5 against the truth: 46.02 dB
    db = -10 * np.log10(5e-5)
    assert noise_corrected(db, 40.0) == pytest.approx(-10 * np.log10(2.5e-5))
    assert noise_corrected(-10 * np.log10(2e-5), 40.0) == float("inf")  # within the reference's noise


def test_a_cached_reference_of_another_size_is_one_line(tmp_path):
    refs = tmp_path / "refs"
    refs.mkdir()
    np.savez(refs / "mitsuba_scene0_2x4.npz", renders=np.zeros((2, 30, 40, 3), np.float32))
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "datagen_quality.py"), "--scenes", "1",
                        "--width", "48", "--height", "36", "--repeats", "1", "--ref-renders", "2", "--ref-spp", "4",
                        "--ref-dir", str(refs), "--cycles-python", str(tmp_path / "none"),
                        "--out", str(tmp_path / "report")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "mitsuba_scene0_2x4.npz" in lines[0] and "40 x 30" in lines[0] and "48 x 36" in lines[0]
    assert not (tmp_path / "report.md").exists() and not (tmp_path / "report.json").exists()
