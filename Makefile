# Two entry points on a fresh machine: `make run` and `make test`.
# Both create .venv if missing and install the project (torch CPU first).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.resdob-installed
PYTEST_ARGS ?=
# The Python packages whose public API mypy checks.
TYPED := packages/core packages/dynamics packages/estimation packages/learning packages/safety

.PHONY: setup run test test-slow lint typecheck imports pytest clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# torch first, pinned: the CPU build on this machine kind; an unpinned
	# resolver run would fetch a multi-GB CUDA build instead.
	$(BIN)/python -m pip install --quiet --disable-pip-version-check torch==2.13.0
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[all,dev]'
	@touch $(STAMP)

setup: $(STAMP)

## The main job on built-in defaults.
run: setup
	$(BIN)/resdob perf --quick

## Quality gates + the test suite (slow tests excluded).
test: setup lint typecheck imports pytest

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: setup
	$(BIN)/mypy $(TYPED)

imports: setup
	$(BIN)/python .ci/lint_imports.py

pytest: setup
	HYPOTHESIS_PROFILE=$${HYPOTHESIS_PROFILE:-ci} $(BIN)/python -m pytest -n 2 -m "not slow" $(PYTEST_ARGS)

## Tests marked slow (CI runs them when its time budget allows).
test-slow: setup
	HYPOTHESIS_PROFILE=$${HYPOTHESIS_PROFILE:-ci} $(BIN)/python -m pytest -n 2 -m slow $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis build *.egg-info
