"""The built-in set ships as data; its generator reproduces it, stays within its memory
budget, and a killed run leaves nothing behind.

- ``python -m datagen.objects.build`` under the locked library versions writes exactly the
  committed files (a mesh library whose output changes fails here, not in users' data);
  a build killed with SIGKILL leaves its temporary folder, which the next run removes.
- The uniform resampling refuses a grid over the budget in one line before any work, and a
  resampling that grows without bound dies in its memory-limited child process as one line:
  ``tests/data/square_socket_manifold3d-4.0.0.npz`` is built-in part 6 as manifold3d 4.0.0
  makes it, on which MeshLab's resampling grew past 24 GB of this machine.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from datagen.objects import parts, remesh, sets
from prima6d_common.limits import BudgetError

REPO = Path(__file__).resolve().parents[2]
M4_SOCKET = REPO / "tests" / "data" / "square_socket_manifold3d-4.0.0.npz"


def test_killed_build_is_cleaned_and_the_rebuild_equals_the_shipped_files(tmp_path):
    out = tmp_path / "bi"
    cmd = [sys.executable, "-m", "datagen.objects.build", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not list(out.glob(".models*.tmp*")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    stale = list(out.glob(".*.tmp*"))
    assert stale and not (out / "models_eval").exists()  # killed mid-way: a temporary, no result

    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["models", "models_eval"]  # the stale one is gone
    shipped = sets.builtin_root()
    for sub in ("models", "models_eval"):
        names = sorted(p.name for p in (shipped / sub).iterdir())
        assert names == sorted(p.name for p in (out / sub).iterdir())
        assert len(names) == len(parts.builtin_parts_meta()) + 1  # the PLYs and models_info.json
        for n in names:
            assert (shipped / sub / n).read_bytes() == (out / sub / n).read_bytes(), f"{sub}/{n} differs"


def test_the_shipped_set_is_small():
    total = sum(p.stat().st_size for p in sets.builtin_root().rglob("*") if p.is_file())
    assert total < 6 * 2**20


def test_a_grid_over_budget_is_refused_before_any_work():
    v, f = parts.mesh_arrays(parts.builtin_parts()[5])
    # 72 x 72 x 34 mm at 0.05 mm: (1440 + 4)^2 x (680 + 4) cells x 96 bytes = 130,000 MB
    t = time.perf_counter()
    with pytest.raises(BudgetError) as e:
        remesh.remesh_for_eval_limited(v, f, 0.05, name="built-in part 6", limit_mb=4096)
    assert time.perf_counter() - t < 1.0  # refused from the estimate, nothing ran
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("built-in part 6: uniform resampling: needs about")
    assert "1444 x 1444 x 684 cells of 0.05 mm" in msg and "over the 4,096 MB limit" in msg
    expected_mb = 1444 * 1444 * 684 * remesh.BYTES_PER_CELL / 2**20
    assert f"{expected_mb:,.0f} MB" in msg


def test_a_resampling_that_grows_without_bound_dies_as_one_line():
    d = np.load(M4_SOCKET)
    v, f = d["vertices"], d["faces"]
    remesh.check_remesh_budget(v, 1.0, "part 6 (manifold3d 4.0.0)", limit_mb=1536)  # its grid fits
    with pytest.raises(BudgetError) as e:
        remesh.remesh_for_eval_limited(v, f, 1.0, name="part 6 (manifold3d 4.0.0)", limit_mb=1536)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("part 6 (manifold3d 4.0.0): uniform resampling: ") and "1,536 MB memory limit" in msg


def test_the_same_mesh_from_the_locked_manifold3d_resamples_within_budget():
    v, f = parts.mesh_arrays(parts.builtin_parts()[5])
    ve, fe, ne = remesh.remesh_for_eval_limited(v, f, 1.0, name="built-in part 6", limit_mb=1536)
    assert len(ve) > 2000 and fe.max() < len(ve) and np.allclose(np.linalg.norm(ne, axis=1), 1, atol=1e-3)
