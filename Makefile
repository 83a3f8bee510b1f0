# ELD Mocap Cleanup. `make demo` and `make test` set up what they need on first use.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c

# bpy wheels are built for CPython 3.11.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
VENV42 := .venv-bpy42
PY := $(VENV)/bin/python
PY42 := $(VENV42)/bin/python
PYTEST_FLAGS ?= -q

.PHONY: help venv venv42 lint test test-core test-blender test-blender42 demo clean

help:
	@echo "make demo   - clean the bundled noisy take headless and write out/ (before/after picture)"
	@echo "make test   - ruff, core tier, Blender tier on bpy 5.0.1 and again on bpy 4.2 LTS"

$(VENV)/.installed: requirements/dev.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "bpy wheels need Python 3.11, got " + sys.version'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements/dev.txt
	touch $@

$(VENV42)/.installed: requirements/bpy42.txt
	$(PYTHON) -m venv $(VENV42)
	$(PY42) -m pip install --quiet --disable-pip-version-check -r requirements/bpy42.txt
	touch $@

venv: $(VENV)/.installed
venv42: $(VENV42)/.installed

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test-core: venv
	$(PY) -m pytest $(PYTEST_FLAGS) tests/core

test-blender: venv
	ELD_EXPECT_BLENDER=5.0 $(PY) -m pytest $(PYTEST_FLAGS) tests/blender

test-blender42: venv42
	ELD_EXPECT_BLENDER=4.2 $(PY42) -m pytest $(PYTEST_FLAGS) tests/blender

test: lint test-core test-blender test-blender42

demo: venv
	$(PY) -m demo.run_demo

clean:
	rm -rf $(VENV) $(VENV42) out build .pytest_cache .ruff_cache
