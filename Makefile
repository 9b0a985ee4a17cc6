# Set-up and entry points. `make demo` and `make test` each do the whole set-up first.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
APT_PACKAGES := libllvm19 libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 libglu1-mesa
STAMP := $(VENV)/.installed

.PHONY: setup system-deps demo test clean

setup: $(STAMP)

# Debian packages: libllvm19 for Mitsuba's llvm variant, Mesa EGL/OSMesa for headless pyrender.
system-deps:
	@if ! dpkg -s $(APT_PACKAGES) >/dev/null 2>&1; then \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $(APT_PACKAGES); \
	fi

# torch==2.13.0 first: pip takes the CPU build from this machine's disk, and the
# pinned requirement keeps the package install from pulling a CUDA build.
$(STAMP): pyproject.toml | system-deps
	test -x $(PY) || python3.11 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

# The main job on the built-in objects: training data and robot scans, the pose networks,
# single-view prediction (RGB, RGB + ICP), slam refinement, evaluation and the table
# (prima6d/demo.py); everything under out/demo, and a second run reuses what is complete.
demo: setup
	$(VENV)/bin/prima6d demo --config configs/demo/default.yaml --out out/demo

test: setup
	PYOPENGL_PLATFORM=egl $(VENV)/bin/python -m pytest -q

clean:
	rm -rf out .pytest_cache
