"""The install: the lock is the environment, and the base install is the metrics package alone.

- The test environment (``make setup``) holds exactly the packages of requirements.lock,
  at their versions (``pip freeze``, which leaves out the installer's own pip and setuptools), and the lock satisfies every range of pyproject.toml.
- A fresh virtual environment with the base install only (``pip install .`` at the locked
  versions) imports ``evaluation``, runs ``evaluate`` to score the ground truth of the
  real LM-O sample as 1.0, and has no torch, Mitsuba, gtsam, pymeshlab or OpenGL.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from evaluation import bop

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements.lock"
_PIN = re.compile(r"^([A-Za-z0-9_.-]+)==(\S+)")


def _locked() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        m = _PIN.match(line)
        if m:
            pins[canonicalize_name(m.group(1))] = m.group(2)
    return pins


def _freeze(python: Path | str) -> dict[str, str]:
    r = subprocess.run([str(python), "-m", "pip", "freeze", "--exclude-editable"],
                       capture_output=True, text=True, check=True)
    out = {}
    for line in r.stdout.splitlines():
        if line.startswith("prima6d @ "):  # this project, installed from a folder
            continue
        m = _PIN.match(line)
        assert m, f"unpinned entry in pip freeze: {line!r}"
        out[canonicalize_name(m.group(1))] = m.group(2)
    return out


def test_lock_pins_everything_once_and_satisfies_pyproject():
    lines = [ln for ln in LOCK.read_text().splitlines() if ln and not ln.lstrip().startswith("#")]
    assert all(_PIN.match(ln) for ln in lines), [ln for ln in lines if not _PIN.match(ln)]
    pins = _locked()
    assert len(pins) == len(lines)  # each package once
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = list(meta["dependencies"])
    for name, extra in meta["optional-dependencies"].items():
        reqs += [r for r in extra if not r.startswith(meta["name"] + "[")]
    for spec in reqs:
        r = Requirement(spec)
        name = canonicalize_name(r.name)
        assert name in pins, f"{spec}: not in the lock"
        assert r.specifier.contains(Version(pins[name]), prereleases=True), f"{spec}: locked {pins[name]}"
    assert pins["torch"].endswith("+cpu")  # the CPU build on this machine's disk


def test_this_environment_is_the_lock():
    assert _freeze(sys.executable) == _locked()


def _copy_source(dst: Path) -> Path:
    """The tracked project files (a build must not write into the checkout)."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True,
                           text=True, check=True).stdout.split()
    for rel in files:
        if (REPO / rel).is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, dst / rel)
    return dst


def test_base_install_is_evaluation_alone(tmp_path, lmo_dev):
    src = _copy_source(tmp_path / "src")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py, bin_ = venv / "bin" / "python", venv / "bin"
    pins = _locked()
    pip = [str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    r = subprocess.run(pip + ["-c", str(LOCK), str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]

    installed = _freeze(py)
    assert all(pins.get(k) == v for k, v in installed.items()), \
        {k: (v, pins.get(k)) for k, v in installed.items() if pins.get(k) != v}
    for heavy in ("torch", "mitsuba", "drjit", "gtsam", "pymeshlab", "pyopengl", "manifold3d", "albumentations"):
        assert heavy not in installed, heavy
    for mod in ("torch", "mitsuba", "gtsam", "pymeshlab", "OpenGL"):
        r = subprocess.run([str(py), "-c", f"import {mod}"], capture_output=True, text=True)
        assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr, mod
    r = subprocess.run([str(py), "-c", "import evaluation, evaluation.bop19, evaluation.errors, "
                        "evaluation.calibration, evaluation.raster, evaluation.geometry.symmetry"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr

    res = tmp_path / "gt_lmo-test.csv"
    subprocess.run([str(py), "-m", "evaluation.gt_results", "--dataset", str(lmo_dev), "--out", str(res)],
                   check=True, capture_output=True, cwd=tmp_path)

    def evaluate(out: str, *args: str) -> dict:
        r = subprocess.run([str(bin_ / "evaluate"), "--dataset", str(lmo_dev), "--results", str(res),
                            "--out", str(tmp_path / out), *args], capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads((tmp_path / out / "scores.json").read_text())

    # all 20 images: MSSD and MSPD (depth, which VSD needs, exists for image 3 only)
    s = evaluate("all", "--metric", "mssd,mspd")
    assert s["bop19_average_recall_mssd"] == 1.0 and s["bop19_average_recall_mspd"] == 1.0, s
    # image 3 with its depth: the whole BOP19 score, VSD rasterized without pymeshlab
    targets = [t for t in bop.read_targets(bop.targets_path(lmo_dev, "test")) if t.im_id == 3]
    assert targets
    bop.write_targets(tmp_path / "targets_im3.json", targets)
    s = evaluate("im3", "--metric", "bop", "--targets", str(tmp_path / "targets_im3.json"))
    assert s["bop19_average_recall"] == 1.0 and s["bop19_average_recall_vsd"] == 1.0, s
