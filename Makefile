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

.PHONY: help venv venv42 lint test test-core test-export test-blender test-blender42 demo models evaluate extension bench clean

help:
	@echo "make demo   - clean the bundled noisy take headless and write out/ (before/after picture)"
	@echo "make test   - ruff, core tier, export tier (torch -> ONNX), Blender tier on bpy 5.0.1 and on bpy 4.2 LTS"
	@echo "make models - train and export the shipped models (about 45 minutes on 2 cores)"
	@echo "make evaluate - the evaluation tables on the held-out test subjects, to out/eval"
	@echo "make extension - the extension zips, one per platform with its onnxruntime wheel, to build/extension/dist"
	@echo "make bench  - the speed benchmarks (they print their numbers and ratios)"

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

test-export: venv
	$(PY) -m pytest $(PYTEST_FLAGS) tests/export

test-blender: venv
	ELD_EXPECT_BLENDER=5.0 $(PY) -m pytest $(PYTEST_FLAGS) tests/blender

test-blender42: venv42
	ELD_EXPECT_BLENDER=4.2 $(PY42) -m pytest $(PYTEST_FLAGS) tests/blender

test: lint test-core test-export test-blender test-blender42

demo: venv
	$(PY) -m demo.run_demo

CHECKPOINTS := checkpoints
models: venv
	$(PY) -m model_export.train --config eld --out $(CHECKPOINTS)/eld.pt
	$(PY) -m model_export.train --config eld_paper --out $(CHECKPOINTS)/eld_paper.pt
	$(PY) -m model_export.train --config bra --out $(CHECKPOINTS)/bra.pt
	$(PY) -m model_export.export $(CHECKPOINTS)/eld.pt eld_blender/models/eld.onnx
	$(PY) -m model_export.export $(CHECKPOINTS)/eld_paper.pt eld_blender/models/eld_paper.onnx
	$(PY) -m model_export.export $(CHECKPOINTS)/bra.pt model_export/models/bra.onnx

evaluate: venv
	$(PY) -m model_export.evaluate --subjects 02,05 --out out/eval
	$(PY) -m model_export.report out/eval/results.json docs/RESULTS.md

extension: venv
	$(PY) tools/build_extension.py --out build/extension

bench: venv
	$(PY) -m benchmarks.core_speed
	$(PY) -m benchmarks.speed

clean:
	rm -rf $(VENV) $(VENV42) out build .pytest_cache .ruff_cache
