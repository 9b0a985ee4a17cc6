"""``datagen objects list|export`` run as a user runs them (console scripts)."""

from __future__ import annotations

import json
import subprocess

import pytest

from datagen.objects import sets
from evaluation import bop
from tests.cli import run


def _run(args: list[str], env_extra: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return run(*args, env_extra=env_extra, timeout=300)


def test_list_builtin_shows_symmetry_classes(builtin_set):
    r = _run(["datagen", "objects", "list"], {"COLUMNS": "160"})
    assert r.returncode == 0, r.stderr
    for i in builtin_set.obj_ids:
        assert builtin_set.names[i] in r.stdout
    assert "continuous" in r.stdout and "discrete 6-fold (6 poses)" in r.stdout and "none" in r.stdout
    assert "discrete 4-fold (8 poses)" in r.stdout  # the square washer's D4 group


def test_export_builtin(builtin_set, tmp_path):
    r = _run(["datagen", "objects", "export", "--objects", "builtin", "--out", str(tmp_path / "bi")])
    assert r.returncode == 0, r.stderr
    for sub in ("models", "models_eval"):
        infos = bop.read_models_info(tmp_path / "bi" / sub / "models_info.json")
        assert sorted(infos) == builtin_set.obj_ids
        assert all(bop.model_path(tmp_path / "bi" / sub, i).is_file() for i in infos)
    assert not [p for p in (tmp_path / "bi").iterdir() if p.name.startswith(".")]  # no temporaries left


def test_real_lmo_models_by_path_and_by_name(lmo_dev, tmp_path):
    by_path = sets.resolve(str(lmo_dev))
    assert by_path.obj_ids == [1, 5, 6, 8, 9, 10, 11, 12] and by_path.models_eval_dir is None
    (tmp_path / "lmo").symlink_to(lmo_dev)
    by_name = sets.resolve("lmo", bop_root=tmp_path)
    assert by_name.models_dir == tmp_path / "lmo" / "models"
    assert bop.load_model(by_name.model_path(10)).vertices.shape[1] == 3
    r = _run(["datagen", "objects", "list", "--objects", "lmo", "--bop-root", str(tmp_path)])
    assert r.returncode == 0 and "obj_000010" in r.stdout and "discrete 2-fold" in r.stdout


def test_unknown_object_id_is_a_clear_error(lmo_dev):
    s = sets.resolve(str(lmo_dev))
    with pytest.raises(KeyError, match=r"unknown object id\(s\) \[2\]"):
        s.select([1, 2])
    assert s.select(None) == s.obj_ids


@pytest.mark.parametrize("args,msg", [
    (["--objects", "lmo", "--bop-root", "/nonexistent"], "dataset 'lmo' not found: looked for /nonexistent/lmo"),
    (["--objects", "no-such-set"], "object set 'no-such-set': not 'builtin'"),
])
def test_missing_sets_exit_2_with_one_line(args, msg):
    r = _run(["datagen", "objects", "list", *args], {"BOP_DATASETS": ""})
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and msg in r.stderr and "Traceback" not in r.stderr


def test_corrupt_models_info_exit_2(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "models_info.json").write_text(json.dumps({"1": {"diameter": "big"}}))
    r = _run(["datagen", "objects", "list", "--objects", str(tmp_path)])
    assert r.returncode == 2 and "models_info.json: field '1.diameter'" in r.stderr
    assert r.stderr.count("\n") == 1
