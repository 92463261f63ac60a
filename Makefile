# Fresh Debian machine: `make demo` runs the default scene end to end, `make test` the suite.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
DEB_PACKAGES := liggghts liggghts-doc openmpi-bin

.PHONY: setup system demo test bench clean-runs

setup: system $(STAMP)

# Debian's LIGGGHTS and Open MPI, installed only when missing.
system:
	@if ! command -v liggghts >/dev/null || ! command -v mpirun >/dev/null; then \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $(DEB_PACKAGES); \
	fi

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $@

demo: setup
	$(VENV)/bin/embankment run runs/demo.toml --force

test: setup
	$(VENV)/bin/pytest -q -ra

clean-runs:
	find runs -mindepth 1 -maxdepth 1 -type d -exec rm -rf {} +
