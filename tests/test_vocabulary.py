"""One CLI vocabulary: the same option means the same thing in every command
(prima6d_common.cli), the old spellings still work for one release with one deprecation
line, and nothing the project ships (docs, Makefile, demo, benchmarks, tests) uses them."""

from __future__ import annotations

import ast
import json
import re
import shlex
from pathlib import Path

import pytest
import typer

from prima6d_common.cli import OptionError
from tests.cli import run

REPO = Path(__file__).resolve().parents[1]
PROGS = ("datagen", "model", "slam", "evaluate", "prima6d")


def _apps() -> dict:
    from datagen.cli import app as datagen
    from evaluation.cli import app as evaluate
    from model.cli import app as model
    from prima6d.cli import app as prima6d
    from slam.cli import app as slam

    apps = {"datagen": datagen, "model": model, "slam": slam, "evaluate": evaluate, "prima6d": prima6d}
    return {k: typer.main.get_command(v) for k, v in apps.items()}


def _commands() -> dict:
    """(prog, sub, ...) -> command, for every command and group of the five tools."""
    out: dict = {}

    def walk(path: tuple[str, ...], cmd) -> None:
        out[path] = cmd
        for name, sub in getattr(cmd, "commands", {}).items():
            walk((*path, name), sub)

    for prog, cmd in _apps().items():
        walk((prog,), cmd)
    return out


def _options(cmd) -> tuple[set[str], dict[str, str]]:
    """(visible option names, {deprecated name: its new name}) of a command."""
    visible, old = set(), {}
    for p in cmd.params:
        if getattr(p, "param_type_name", "") != "option":
            continue
        if p.hidden:
            m = re.fullmatch(r"Old name of (--[a-z-]+)\.", p.help or "")
            assert m, f"{cmd.name}: hidden option {p.opts} must say 'Old name of --NEW.'"
            old |= dict.fromkeys(p.opts, m[1])
        else:
            visible |= set(p.opts) | set(getattr(p, "secondary_opts", []))
    return visible, old


COMMANDS = _commands()
#: Subcommands that name their tool alone ("train" is model's, "refine" slam's, ...).
UNIQUE_SUBCOMMANDS = {
    sub: progs[0] for sub, progs in
    {p[1]: [q[0] for q in COMMANDS if len(q) == 2 and q[1] == p[1]] for p in COMMANDS if len(p) == 2}.items()
    if len(progs) == 1 and sub not in ("objects", "info")}
#: The deprecated spellings and their new names, per command (introspected from the CLIs).
DEPRECATED = {path: _options(cmd)[1] for path, cmd in COMMANDS.items() if _options(cmd)[1]}


def test_the_old_spellings_are_the_issues_list():
    # The renames the vocabulary asks for (issue #16), written out by hand.
    assert DEPRECATED == {
        ("datagen", "objects", "list"): {"--set": "--objects"},
        ("datagen", "objects", "export"): {"--set": "--objects"},
        ("datagen", "render"): {"--out": "--dataset"},
        ("datagen", "scan"): {"--out": "--dataset"},
        ("model", "train"): {"--data": "--dataset", "--out": "--run", "--objects": "--obj-ids"},
        ("model", "predict"): {"--data": "--dataset", "--weights": "--run", "--objects": "--obj-ids"},
        ("slam", "refine"): {"--data": "--dataset"},
        ("slam", "simulate"): {"--data": "--dataset", "--objects": "--n-objects"},
    }


def test_one_meaning_per_option_name():
    # --dataset, --run, --obj-ids, --objects, --n-objects and --set mean one thing wherever they appear.
    meaning = {"--dataset": "dataset", "--run": "run folder", "--obj-ids": "object ids", "--n-objects": "count",
               "--objects": "object set", "--set": "KEY=VALUE"}
    for path, cmd in COMMANDS.items():
        for p in cmd.params:
            if getattr(p, "param_type_name", "") != "option" or p.hidden:
                continue
            for opt in set(p.opts) & set(meaning):
                text = f"{p.help} {p.metavar}".lower()
                if opt == "--set":
                    assert p.metavar == "KEY=VALUE", (path, opt)
                elif opt == "--obj-ids":
                    assert p.metavar == "IDS" and "10,5" in text, (path, opt)
                elif opt == "--objects":
                    assert "builtin" in text, (path, opt)
                elif opt == "--n-objects":
                    assert "instances" in text, (path, opt)
                elif opt == "--dataset":
                    assert "dataset" in text and "bop" in text, (path, opt)
                elif opt == "--run":
                    assert "run folder" in text, (path, opt)


# --------------------------------------------------------------------------- what the project ships

_STOP = {";", "|", "||", "&&", "&", ")", "(", "#", ">", "<", "2>&1"}


def _invocations_in_text(text: str) -> list[tuple[int, tuple[str, ...], list[str]]]:
    """(line, command path, option names) of each tool invocation in shell-like text
    (code blocks, inline code, Makefile recipes; backslash continuations joined)."""
    found = []
    lines = text.splitlines()
    joined, starts = [], []
    for i, line in enumerate(lines, 1):
        if joined and joined[-1].rstrip().endswith("\\"):
            joined[-1] = joined[-1].rstrip()[:-1] + " " + line
        else:
            joined.append(line)
            starts.append(i)
    for start, line in zip(starts, joined, strict=True):
        for chunk in re.split(r"`+", line):  # inline code spans and plain text alike
            try:
                tokens = shlex.split(chunk, comments=True)
            except ValueError:
                tokens = chunk.split()
            for i, t in enumerate(tokens):
                prog = Path(t).name
                if t in ("-m",) and i + 1 < len(tokens) and tokens[i + 1].endswith(".cli"):
                    prog = tokens[i + 1].split(".")[0]
                    i += 1
                elif prog not in PROGS:
                    continue
                if prog not in PROGS:
                    continue
                path = (prog,)
                rest = tokens[i + 1:]
                while rest and (*path, rest[0]) in COMMANDS:
                    path, rest = (*path, rest[0]), rest[1:]
                opts = []
                for r in rest:
                    if r in _STOP or r.startswith("$("):
                        break
                    if r.startswith("--"):
                        opts.append(r.split("=", 1)[0])
                found.append((start, path, opts))
    return found


def _invocations_in_python(src: str) -> list[tuple[int, tuple[str, ...], list[str]]]:
    """The same for argument lists in Python: a list, tuple or call whose string items start
    with a tool name (or ``console_script("tool")``) followed by its subcommands."""
    found = []
    for node in ast.walk(ast.parse(src)):
        items = node.elts if isinstance(node, ast.List | ast.Tuple) else node.args if isinstance(node, ast.Call) else None
        if not items:
            continue
        words: list[str | None] = []
        for it in items:
            if isinstance(it, ast.Constant) and isinstance(it.value, str):
                words.append(it.value)
            elif isinstance(it, ast.Call) and getattr(it.func, "id", "") == "console_script" and it.args:
                words.append(getattr(it.args[0], "value", None))
            else:
                words.append(None)
        first = next((w for w in words if w is not None), None)
        if isinstance(node, ast.Call) and first in UNIQUE_SUBCOMMANDS and any(
                w and w.startswith("--") for w in words):
            # a test's helper that puts the tool in front: _cli("train", ...), _slam(mp, capsys, "refine", ...)
            k = words.index(first)
            found.append((node.lineno, (UNIQUE_SUBCOMMANDS[first], first),
                          [r.split("=", 1)[0] for r in words[k + 1:] if r and r.startswith("--")]))
            continue
        for i, w in enumerate(words):
            if w is None or Path(w).name not in PROGS:
                continue
            path = (Path(w).name,)
            rest = words[i + 1:]
            while rest and rest[0] is not None and (*path, rest[0]) in COMMANDS:
                path, rest = (*path, rest[0]), rest[1:]
            if len(path) == 1 and path[0] != "evaluate":
                continue  # a bare tool name in a list is not an invocation
            found.append((node.lineno, path, [r.split("=", 1)[0] for r in rest if r and r.startswith("--")]))
            break
    return found


def _shipped_files() -> list[Path]:
    files = [REPO / "README.md", REPO / "Makefile", *sorted((REPO / "docs").glob("*.md")),
             *sorted((REPO / "benchmarks").rglob("*.md")), *sorted((REPO / "benchmarks").rglob("*.sh")),
             *sorted((REPO / ".ci").glob("*"))]
    for pkg in ("benchmarks", "prima6d", "tests", "datagen", "model", "slam", "evaluation"):
        files += sorted((REPO / pkg).rglob("*.py"))
    return [f for f in files if f.is_file()]


#: Tests that use the old spellings on purpose (they check the deprecation path).
DEPRECATION_TESTS = {"tests/test_vocabulary.py"}


def test_scanner_finds_invocations():
    text = ("x `model train --data d --objects 10 --run r` y\n"
            "```bash\ndatagen render --objects builtin \\\n    --out o  # --data not an option\n```\n"
            "torchrun -m model.cli train --dataset d\nslam refine --dataset d | tee --out\n")
    assert _invocations_in_text(text) == [(1, ("model", "train"), ["--data", "--objects", "--run"]),
                                          (3, ("datagen", "render"), ["--objects", "--out"]),
                                          (6, ("model", "train"), ["--dataset"]),
                                          (7, ("slam", "refine"), ["--dataset"])]
    src = ('run("model", "predict", "--data", d)\n'
           'x = (console_script("slam"), "refine", "--dataset", d)\n'
           'y = ["evaluate", "--metric", "bop"]\n'
           '_cli("train", "--out", r)\n'
           '_slam(mp, capsys, "simulate", "--objects", 3)\n')
    assert _invocations_in_python(src) == [(1, ("model", "predict"), ["--data"]),
                                           (2, ("slam", "refine"), ["--dataset"]),
                                           (3, ("evaluate",), ["--metric"]),
                                           (4, ("model", "train"), ["--out"]),
                                           (5, ("slam", "simulate"), ["--objects"])]


def test_nothing_shipped_uses_an_old_spelling():
    bad, seen = [], 0
    for f in _shipped_files():
        rel = f.relative_to(REPO).as_posix()
        if rel in DEPRECATION_TESTS:
            continue
        text = f.read_text(encoding="utf-8")
        calls = _invocations_in_python(text) if f.suffix == ".py" else _invocations_in_text(text)
        for line, path, opts in calls:
            seen += 1
            visible, old = _options(COMMANDS[path])
            for o in opts:
                if o in old:
                    bad.append(f"{rel}:{line}: {' '.join(path)} {o} (now {old[o]})")
                elif o not in visible and o != "--help" and not (len(path) == 1 and path != ("evaluate",)):
                    bad.append(f"{rel}:{line}: {' '.join(path)} {o} is not an option")
    assert seen > 100, seen  # the scanner sees the project's many invocations
    assert not bad, "\n".join(bad)


# --------------------------------------------------------------------------- the deprecation path

def _warned(stderr: str, prog: str, old: str, new: str) -> bool:
    return f"{prog}: warning: {old} is deprecated and will be removed in 0.2; use {new}" in stderr


def test_old_spellings_still_work_with_one_line(tmp_path):
    r = run("datagen", "objects", "list", "--set", "builtin")
    assert r.returncode == 0 and "l_bracket" in r.stdout, r.stderr
    assert _warned(r.stderr, "datagen", "--set", "--objects") and r.stderr.count("warning") == 1

    r = run("slam", "simulate", "--out", tmp_path / "sim", "--objects", "2", "--frames", "3", "--data",
            tmp_path / "missing")
    assert r.returncode == 2 and str(tmp_path / "missing") in r.stderr  # --data reached the command
    assert _warned(r.stderr, "slam", "--data", "--dataset") and _warned(r.stderr, "slam", "--objects", "--n-objects")
    r = run("slam", "simulate", "--out", tmp_path / "sim", "--objects", "2", "--frames", "3", "--scenes", "1")
    assert r.returncode == 0, r.stderr
    gt = json.loads((tmp_path / "sim" / "test" / "000001" / "scene_gt.json").read_text())
    assert {len(v) for v in gt.values()} == {2}  # --objects 2 became 2 instances per frame

    r = run("model", "train", "--data", tmp_path / "nodata", "--out", tmp_path / "r", "--objects", "3")
    assert r.returncode == 2 and str(tmp_path / "nodata") in r.stderr, r.stderr
    for old, new in (("--data", "--dataset"), ("--out", "--run"), ("--objects", "--obj-ids")):
        assert _warned(r.stderr, "model", old, new), (old, r.stderr)

    r = run("model", "predict", "--data", tmp_path / "nodata", "--weights", tmp_path / "norun", "--out",
            tmp_path / "p_x-test.csv")
    assert r.returncode == 2 and _warned(r.stderr, "model", "--weights", "--run"), r.stderr

    r = run("datagen", "render", "--out", tmp_path / "o", "--config", tmp_path / "none.yaml")
    assert r.returncode == 2 and "none.yaml" in r.stderr and _warned(r.stderr, "datagen", "--out", "--dataset")


def test_new_and_old_spelling_together_is_an_error(tmp_path):
    r = run("slam", "refine", "--dataset", tmp_path, "--data", tmp_path, "--results", "x.csv", "--out", "y.csv")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "slam: error: --dataset: given as both --dataset and --data" in r.stderr


def test_required_options_are_named_when_missing():
    for argv, opt in ((("model", "train"), "--dataset"), (("datagen", "render"), "--dataset"),
                      (("slam", "refine"), "--dataset")):
        r = run(*argv)
        assert r.returncode == 2 and r.stderr.strip() == f"{argv[0]}: error: {opt}: missing (a required option)"


def test_help_shows_only_the_new_names():
    r = run("model", "train", "--help", env_extra={"COLUMNS": "200"})
    assert r.returncode == 0
    for opt in ("--dataset", "--run", "--obj-ids", "--set"):
        assert opt in r.stdout
    assert "--data " not in r.stdout and "--weights" not in r.stdout and "--objects" not in r.stdout


# --------------------------------------------------------------------------- the shared parsers

@pytest.mark.parametrize("items, ids", [
    (["10,5"], [10, 5]), (["10", "5"], [10, 5]), (["10, 5", "7"], [10, 5, 7]), ("3", [3]),
    (["5,5,10"], [5, 10]), (None, None), (["all"], None), ([], None)])
def test_parse_obj_ids(items, ids):
    from prima6d_common.cli import parse_obj_ids

    assert parse_obj_ids(items) == ids


@pytest.mark.parametrize("items", [["0"], ["x"], ["1.5"], ["-3"], ["10;5"]])
def test_parse_obj_ids_rejects(items):
    from prima6d_common.cli import parse_obj_ids

    with pytest.raises(OptionError) as e:
        parse_obj_ids(items)
    assert e.value.option == "--obj-ids" and str(e.value).startswith("--obj-ids: ")


def test_parse_sets():
    from prima6d_common.cli import parse_sets

    assert parse_sets(["train.epochs=3", "objects=[10, 5]", "name=a=b", "x.y= 0.5"]) == {
        "train.epochs": 3, "objects": [10, 5], "name": "a=b", "x.y": 0.5}
    for bad in ("epochs", "=3", "a=[1,"):
        with pytest.raises(OptionError) as e:
            parse_sets([bad])
        assert e.value.option == "--set"


def test_set_overrides_reach_the_config(tmp_path):
    # --set is a config override in datagen too: an invalid value is refused by the config's validation.
    r = run("datagen", "render", "--dataset", tmp_path / "o", "--set", "render.spp=0",
            "--config", REPO / "configs" / "datagen" / "tiny.yaml")
    assert r.returncode == 2 and "render.spp" in r.stderr, r.stderr
    r = run("model", "train", "--dataset", tmp_path, "--run", tmp_path / "r", "--set", "train.epochs=0")
    assert r.returncode == 2 and "train.epochs" in r.stderr, r.stderr
    r = run("slam", "refine", "--dataset", tmp_path, "--results", "x.csv", "--out", "y.csv", "--set",
            "solver.mode=fast")
    assert r.returncode == 2 and "solver.mode" in r.stderr, r.stderr


def test_predict_defaults_agree_between_library_and_cli():
    import inspect

    from model.predict import predict

    lib = inspect.signature(predict).parameters
    cli = {p.name: p.default for p in COMMANDS[("model", "predict")].params}
    assert lib["detections"].default == cli["detections"] == "segnet"
    assert lib["sigma_icp"].default == cli["sigma_icp"]
