# Fresh Debian machine: `make demo` runs the default scene end to end, `make test` the suite.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
# LIGGGHTS and Open MPI; EGL and Mesa for off-screen pictures through pyvista
DEB_PACKAGES := liggghts liggghts-doc openmpi-bin libegl1 libegl-mesa0 libgl1-mesa-dri

.PHONY: setup system demo test bench clean-runs

setup: system $(STAMP)

# Debian's packages, installed only when one is missing.
system:
	@if ! dpkg -s $(DEB_PACKAGES) >/dev/null 2>&1; then \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $(DEB_PACKAGES); \
	fi

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $@

# the default scene end to end: deck, LIGGGHTS, HDF5, analysis and figures, the theory, a picture
demo: setup
	$(VENV)/bin/embankment run runs/demo.toml
	$(VENV)/bin/embankment view runs/demo --png runs/demo/figures/packing.png
	@echo "demo: runs/demo (manifest.json, demo.h5, figures/)"

# two processes; --dist loadfile keeps a file's tests (its module fixtures, its SLURM cluster) in one
test: setup
	$(VENV)/bin/pytest -q -ra --durations=15 -n 2 --dist loadfile

clean-runs:
	find runs -mindepth 1 -maxdepth 1 -type d -exec rm -rf {} +
