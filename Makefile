# tactile-mw: every target a developer or CI needs. `make help` lists them.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.DEFAULT_GOAL := help
.PHONY: help install install-yarp test lint bench demo clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-13s %s\n", $$1, $$2}'

install: $(STAMP) ## create .venv and install the project with its dev extra

$(STAMP): pyproject.toml setup.py tactile_mw/_fast.c
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	@$(PY) -c "import os, tactile_mw.messages as m; c = m.COMPILED; \
		stale = c is not None and os.path.getmtime(c.__file__) < os.path.getmtime('tactile_mw/_fast.c'); \
		print('compiled hot path:', 'NOT rebuilt, the one loaded is older than _fast.c (python setup.py' \
		' build_ext --inplace shows why)' if stale else 'built' if c \
		else 'not built (no C compiler?): ports run in pure Python, slower')"
	touch $(STAMP)

install-yarp: install ## build YARP's Python bindings into .venv (~10 min once, then from the wheel cache)
	bash scripts/install-yarp.sh $(PY)

test: install ## run the test suite
	$(PY) -m pytest

lint: install ## ruff and mypy
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

bench: install ## run the benchmarks (installs the bench extra, eCAL, first); results in bench/results/
	$(PY) -m pip install --quiet -e ".[dev,bench]" || echo "bench: eCAL could not be installed; its rows are skipped"
	$(PY) -m bench

demo: install ## the main job on the embedded single-machine default
	$(VENV)/bin/tmw launch configs/contour_following.yaml --out runs/demo

clean: ## remove the virtual environment and caches
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache build tactile_mw/_fast*.so
