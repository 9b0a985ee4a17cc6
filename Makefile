# Set-up and entry points. `make demo` and `make test` each do the whole set-up first.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
LOCK := requirements.lock
APT_PACKAGES := libllvm19 libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 libglu1-mesa
STAMP := $(VENV)/.installed
# The extras the lock covers: everything ([all] without the self-reference) and [dev].
LOCK_EXTRAS := eval-extra dask datagen model slam dev
# The installer and the lock tool, pinned here: pip and setuptools (which torch requires,
# >= 77) are not in the lock, as pip freeze does not list them; pip-tools lives in its own
# venv (make lock only).
INSTALLER := pip==26.3.1 setuptools==84.2.1
LOCK_VENV := .venv-lock
LOCK_TOOLS := pip==26.3.1 pip-tools==7.7.0

.PHONY: setup system-deps lock demo test clean

setup: $(STAMP)

# Debian packages: libllvm19 for Mitsuba's llvm variant, Mesa EGL/OSMesa for headless pyrender.
system-deps:
	@if ! dpkg -s $(APT_PACKAGES) >/dev/null 2>&1; then \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $(APT_PACKAGES); \
	fi

# Exactly the locked versions and nothing else: --no-deps (a package the lock lacks is an
# error in `pip check`, not a silent download), then what an older lock had is uninstalled
# (names compared in canonical form); torch==2.13.0+cpu is the CPU build on this machine's
# disk. Then this project, editable.
CANON := tr 'A-Z_.' 'a-z--' | sort
$(STAMP): $(LOCK) pyproject.toml | system-deps
	test -x $(PY) || python3.11 -m venv $(VENV)
	$(PY) -m pip install -q $(INSTALLER)
	$(PY) -m pip install -q --no-deps -r $(LOCK)
	comm -23 <($(PY) -m pip freeze --exclude-editable | sed 's/==.*//' | $(CANON)) \
	  <(sed -n 's/^\([A-Za-z0-9._-]*\)==.*/\1/p' $(LOCK) | $(CANON)) | xargs -r $(PY) -m pip uninstall -y -q
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m pip check
	touch $(STAMP)

$(LOCK_VENV):
	python3.11 -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install -q $(LOCK_TOOLS)

# Re-resolve the lock from pyproject.toml's ranges (newest versions that fit), on purpose:
# review the diff, run `make test` (it reinstalls from the new lock), commit both.
lock: | $(LOCK_VENV)
	$(LOCK_VENV)/bin/pip-compile -q --upgrade --strip-extras --no-emit-index-url --no-emit-find-links \
	  $(addprefix --extra ,$(LOCK_EXTRAS)) --output-file $(LOCK) pyproject.toml

# The main job on the built-in objects: training data and robot scans, the pose networks,
# single-view prediction (RGB, RGB + ICP), slam refinement, evaluation and the table
# (prima6d/demo.py); everything under out/demo, and a second run reuses what is complete.
demo: setup
	$(VENV)/bin/prima6d demo --config configs/demo/default.yaml --out out/demo

test: setup
	PYOPENGL_PLATFORM=egl $(VENV)/bin/python -m pytest -q

clean:
	rm -rf out .pytest_cache
