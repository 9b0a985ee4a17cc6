"""Temporaries of dead processes are removed; those of live ones and other files are kept."""

from __future__ import annotations

import os
import subprocess
import sys

from prima6d_common.tmpfiles import clean_stale, pid_alive, tmp_name, writer_pid


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    assert not pid_alive(p.pid)
    return p.pid


def test_names_carry_the_pid():
    assert tmp_name("models") == f".models.tmp{os.getpid()}"
    assert writer_pid(tmp_name("000001", ".png")) == os.getpid()
    assert writer_pid("000001.png") is None and writer_pid(".000001.tmp") is None


def test_stale_temporaries_are_removed_and_others_kept(tmp_path):
    dead = _dead_pid()
    (tmp_path / f".models.tmp{dead}").mkdir()
    (tmp_path / f".models.tmp{dead}" / "obj_000001.ply").write_text("partial")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / f".scores.tmp{dead}.json").write_text("{")
    mine = tmp_path / tmp_name("scene_gt", ".json")
    mine.write_text("{")
    (tmp_path / "keep.json").write_text("{}")
    (tmp_path / ".000003.tmp").mkdir()  # a resumable scene folder: not ours to remove

    assert clean_stale(tmp_path) == [tmp_path / f".models.tmp{dead}"]
    assert (tmp_path / "sub" / f".scores.tmp{dead}.json").exists()  # not recursive
    assert clean_stale(tmp_path, recursive=True) == [tmp_path / "sub" / f".scores.tmp{dead}.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([".000003.tmp", "keep.json", mine.name, "sub"])
    assert clean_stale(tmp_path / "missing") == []
