# engage -- run `make` (or `make help`) to list the targets.
.DEFAULT_GOAL := help
SHELL := /bin/bash

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
SMOKE  ?= 0
JOBS   ?= 2
CHROMIUM ?= /usr/bin/chromium
# One thread per process: torch (OpenMP/MKL) and NumPy/SciPy (OpenBLAS) pools fight over the cores
# otherwise (measured: up to 14x slower, docs/performance.md); engage parallelises over replicates.
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
# (no MPLBACKEND here: kernels must keep their inline backend so executed notebooks show figures)
ALLOW_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root,)

NOTEBOOKS := $(sort $(wildcard notebooks/*.ipynb))

.PHONY: help install lock test test-soak test-fast report lab bench lint typecheck format clean

## Show this help.
help:
	@awk 'BEGIN {FS = ":.*"} /^## / {doc = substr($$0, 4); next} /^[a-zA-Z%\/._-]+:/ && doc {printf "  \033[1m%-18s\033[0m %s\n", $$1, doc; doc = ""} {doc = doc ? doc : ""}' $(MAKEFILE_LIST)

# Every package at the exact version of requirements.lock (torch 2.13.0, the CPU build, among
# them), then engage itself without resolving anything again: a report made in six months runs on
# the same libraries (`make lock` rewrites the lock; the report's provenance says whether the
# environment still matches it).
$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	@# The operator-page test drives Debian's chromium with Playwright (never `playwright install`).
	@# As root, install the package if it is missing; otherwise, or if that fails, say so: the
	@# test then skips, and the install goes on.
	@test -x $(CHROMIUM) || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    export DEBIAN_FRONTEND=noninteractive; \
	    echo "installing Debian's chromium (the operator-page test's browser)"; \
	    apt-get install -y -q chromium >/dev/null 2>&1 \
	      || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium >/dev/null 2>&1; } \
	      || echo "note: could not install Debian's chromium; tests/robot/test_operator_page.py will be skipped"; \
	  else \
	    echo "note: $(CHROMIUM) is missing (as root, apt-get install chromium); tests/robot/test_operator_page.py will be skipped"; \
	  fi; }
	touch $(STAMP)

## Create the virtual environment .venv from requirements.lock (torch 2.13.0 CPU, engage[dev]); idempotent.
install: $(STAMP)

## Rewrite requirements.lock from pyproject.toml (pip-tools), keeping the pins that still resolve.
lock: install
	$(BIN)/pip-compile --quiet --extra dev --strip-extras --no-emit-index-url --no-emit-find-links \
	  --output-file requirements.lock pyproject.toml

# Both cores; a worker that runs out of tests takes some from the other's queue (worksteal):
# with the default load scheduling one worker sat idle for the last ~150 s of the suite.
XDIST := -n 2 --dist worksteal

## Lint, type-check, then run the whole test suite (notebooks in smoke mode, slow tests included), on both cores.
test: install lint typecheck
	$(BIN)/python -m pytest -q $(XDIST) -m "not soak"

## Run the soak tests: the longest runs (memory over 300 full paper days, 5,000 trials on both
## worlds...), left out of `make test` to keep it inside 10 minutes.
test-soak: install
	$(BIN)/python -m pytest -q $(XDIST) -m soak

## Run the test suite without the tests marked slow.
test-fast: install
	$(BIN)/python -m pytest -q $(XDIST) -m "not slow"

## Execute every notebook with papermill into reports/ and write reports/index.md (SMOKE=1: tiny runs; JOBS=2 side by side).
report: install
	$(BIN)/python -m engage.report all --smoke $(SMOKE) --jobs $(JOBS)

## Execute one notebook, e.g. `make reports/notebooks/01-scenario.ipynb`.
reports/notebooks/%.ipynb: notebooks/%.ipynb install
	$(BIN)/python -m engage.report run $< --smoke $(SMOKE)

## Open JupyterLab on notebooks/ with the project's environment as the kernel.
lab: install
	$(BIN)/python -m ipykernel install --sys-prefix --name engage --display-name "engage (.venv)" >/dev/null
	$(BIN)/jupyter lab --notebook-dir=notebooks $(ALLOW_ROOT)

## Print the benchmark of GP update paths and studies (one run, ratios to the GPyTorch rebuild),
## every study also on BENCH_AGAINST (the main issue 16 started from) with the ratio; the studies
## are also drawn into BENCH_PLOT.
BENCH_AGAINST ?= 9ffd9fa
BENCH_PLOT ?= reports/figures/bench-studies.png
bench: install
	mkdir -p $(dir $(BENCH_PLOT))
	$(BIN)/engage bench --against $(BENCH_AGAINST) --plot $(BENCH_PLOT)

## Lint and check formatting with ruff.
lint: install
	$(BIN)/ruff check engage tests
	$(BIN)/ruff format --check engage tests

## Type-check engage/ with mypy (the strictness is pyproject.toml's [tool.mypy]).
typecheck: install
	$(BIN)/mypy

## Format the code with ruff.
format: install
	$(BIN)/ruff format engage tests
	$(BIN)/ruff check --fix engage tests

## Remove the report outputs and caches (keeps .venv).
clean:
	rm -rf reports/notebooks reports/html reports/figures reports/tables reports/robot reports/index.md .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -not -path './.venv/*' -exec rm -rf {} +
