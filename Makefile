# ELD Mocap Cleanup. `make demo` and `make test` set up what they need on first use.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c

# Blender 4.2 to 5.0 run Python 3.11, 5.1 on run Python 3.13: each bpy wheel wants its own venv.
PYTHON ?= $(shell tools/find_python.sh 3.11)
PYTHON313 ?= $(shell tools/find_python.sh 3.13)
VENV := .venv
VENVRUN := .venv-run
VENVORTW := .venv-onnxruntime-windows
VENV42 := .venv-bpy42
VENV45 := .venv-bpy45
VENV53 := .venv-bpy53
VENVNP2 := .venv-numpy2
PY := $(VENV)/bin/python
PYRUN := $(VENVRUN)/bin/python
PYORTW := $(VENVORTW)/bin/python
PY42 := $(VENV42)/bin/python
PY45 := $(VENV45)/bin/python
PY53 := $(VENV53)/bin/python
PYNP2 := $(VENVNP2)/bin/python
PYTEST_FLAGS ?= -q

.PHONY: help venv venv-run venv-ortw test-runtime test-onnxruntime venv42 venv45 venv53 venvnp2 lint test test-core test-export test-blender test-blender50 \
	test-blender42 test-blender45 test-blender53 test-numpy2 demo models evaluate extension bench clean

help:
	@echo "make demo   - clean the bundled noisy take headless and write out/ (before/after picture)"
	@echo "make test   - ruff, core tier, export tier (torch -> ONNX), Blender tiers on 5.0, 4.2 LTS, 4.5 LTS and 5.3,"
	@echo "              core and export again under numpy 2 with the project's deprecation warnings as errors,"
	@echo "              the runtime environment alone, and the Windows zip's onnxruntime against the shipped one"
	@echo "make models - train and export the shipped models (about 45 minutes on 2 cores)"
	@echo "make evaluate - the evaluation tables on the held-out test subjects, to out/eval"
	@echo "make extension - the extension zips, one per platform with its onnxruntime wheels, to build/extension/dist"
	@echo "make bench  - the speed benchmarks on Blender 5.0 and 5.3 (they print their numbers and ratios)"

# $(call make_venv,python,venv,requirements,what needs it,X.Y,the variable that names the python)
define make_venv
	@test -n "$(1)" || { echo "error: $(4) needs Python $(5), and none was found. Install it (pyenv install $(5), or your system's python$(5) package) or name it: make $(6)=/path/to/python$(5)" >&2; exit 1; }
	@$(1) -c 'import sys; assert sys.version_info[:2] == tuple(map(int, "$(5)".split("."))), "$(1) is Python " + sys.version + ", not $(5)"'
	$(1) -m venv $(2)
	$(2)/bin/python -m pip install --quiet --disable-pip-version-check -r $(3)
	touch $@
endef

# The runtime alone (bpy, numpy, onnxruntime, matplotlib for the picture): what `make demo` needs.
$(VENVRUN)/.installed: requirements/run.txt
	$(call make_venv,$(PYTHON),$(VENVRUN),requirements/run.txt,the runtime environment (bpy 5.0.1),3.11,PYTHON)

# The runtime plus the development tools (torch, onnx, scipy, pytest, ruff): what `make test` needs.
$(VENV)/.installed: requirements/dev.txt requirements/run.txt
	$(call make_venv,$(PYTHON),$(VENV),requirements/dev.txt,the development environment (bpy 5.0.1),3.11,PYTHON)

$(VENVORTW)/.installed: requirements/onnxruntime_windows.txt
	$(call make_venv,$(PYTHON),$(VENVORTW),requirements/onnxruntime_windows.txt,the Windows onnxruntime check,3.11,PYTHON)

$(VENV42)/.installed: requirements/bpy42.txt
	$(call make_venv,$(PYTHON),$(VENV42),requirements/bpy42.txt,the Blender 4.2 LTS tier,3.11,PYTHON)

$(VENV45)/.installed: requirements/bpy45.txt
	$(call make_venv,$(PYTHON),$(VENV45),requirements/bpy45.txt,the Blender 4.5 LTS tier,3.11,PYTHON)

$(VENV53)/.installed: requirements/bpy53.txt
	$(call make_venv,$(PYTHON313),$(VENV53),requirements/bpy53.txt,the Blender 5.3 tier (bpy 5.3.1),3.13,PYTHON313)

$(VENVNP2)/.installed: requirements/numpy2.txt
	$(call make_venv,$(PYTHON),$(VENVNP2),requirements/numpy2.txt,the numpy 2 tier of the offline tools,3.11,PYTHON)

venv: $(VENV)/.installed
venv-run: $(VENVRUN)/.installed
venv-ortw: $(VENVORTW)/.installed
venv42: $(VENV42)/.installed
venv45: $(VENV45)/.installed
venv53: $(VENV53)/.installed
venvnp2: $(VENVNP2)/.installed

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test-core: venv
	ELD_EXPECT_NUMPY=1. $(PY) -m pytest $(PYTEST_FLAGS) tests/core

test-export: venv
	$(PY) -m pytest $(PYTEST_FLAGS) tests/export

test-blender50: venv
	ELD_EXPECT_BLENDER=5.0 ELD_EXPECT_NUMPY=1. $(PY) -m pytest $(PYTEST_FLAGS) tests/blender

test-blender42: venv42
	ELD_EXPECT_BLENDER=4.2 ELD_EXPECT_NUMPY=1. $(PY42) -m pytest $(PYTEST_FLAGS) tests/blender

test-blender45: venv45
	ELD_EXPECT_BLENDER=4.5 ELD_EXPECT_NUMPY=1. $(PY45) -m pytest $(PYTEST_FLAGS) tests/blender

# The current release: Python 3.13 and numpy 2.x; the core runs here too, warnings from our modules are errors.
test-blender53: venv53
	ELD_EXPECT_BLENDER=5.3 ELD_EXPECT_NUMPY=2. ELD_STRICT_WARNINGS=1 $(PY53) -m pytest $(PYTEST_FLAGS) tests/core tests/blender

test-blender: test-blender50 test-blender42 test-blender45 test-blender53

# The offline tools (training, export, evaluation) and the core under numpy 2 with torch.
test-numpy2: venvnp2
	ELD_EXPECT_NUMPY=2. ELD_STRICT_WARNINGS=1 $(PYNP2) -m pytest $(PYTEST_FLAGS) tests/core tests/export

# The runtime environment holds what the add-on, the batch and the demo import, and no development tool.
test-runtime: venv-run
	$(PYRUN) tools/check_runtime.py

# The onnxruntime the windows-x64 zip pins (its Linux wheel) cleans as the shipped one does, within 1e-5 cm.
test-onnxruntime: venv venv-ortw
	$(PYORTW) tools/onnxruntime_parity.py --write out/onnxruntime_parity.npz
	$(PY) tools/onnxruntime_parity.py --compare out/onnxruntime_parity.npz

test: lint test-core test-export test-blender test-numpy2 test-runtime test-onnxruntime

demo: venv-run
	$(PYRUN) -m demo.run_demo

CHECKPOINTS := checkpoints
models: venv
	$(PY) -m model_export.train --config eld --out $(CHECKPOINTS)/eld.pt
	$(PY) -m model_export.train --config eld_paper --out $(CHECKPOINTS)/eld_paper.pt
	$(PY) -m model_export.train --config bra --out $(CHECKPOINTS)/bra.pt
	$(PY) -m model_export.train --config smoothnet --out $(CHECKPOINTS)/smoothnet.pt
	$(PY) -m model_export.export $(CHECKPOINTS)/eld.pt eld_blender/models/eld.onnx
	$(PY) -m model_export.export $(CHECKPOINTS)/eld_paper.pt eld_blender/models/eld_paper.onnx
	$(PY) -m model_export.export $(CHECKPOINTS)/bra.pt model_export/models/bra.onnx
	$(PY) -m model_export.export $(CHECKPOINTS)/smoothnet.pt model_export/models/smoothnet.onnx

evaluate: venv
	$(PY) -m model_export.evaluate --subjects 02,05 --out out/eval
	$(PY) -m model_export.report out/eval/results.json docs/RESULTS.md

extension: venv
	$(PY) tools/build_extension.py --out build/extension

bench: venv venv53
	$(PY) -m benchmarks.core_speed
	$(PY) -m benchmarks.speed
	$(PY) -m benchmarks.batch_memory
	$(PY) -m benchmarks.fbx_batch
	$(PY) -m benchmarks.reduce_keys
	$(PY53) -m benchmarks.speed

clean:
	rm -rf $(VENV) $(VENVRUN) $(VENVORTW) $(VENV42) $(VENV45) $(VENV53) $(VENVNP2) out build .pytest_cache .ruff_cache
