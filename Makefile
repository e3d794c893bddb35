# Two entry points on a fresh machine: `make run` and `make test`.
# Both create .venv if missing and install the project (torch CPU first).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.resdob-installed
PYTEST_ARGS ?=
# Two xdist workers on two cores: keep BLAS/OpenMP/torch single-threaded so
# they do not oversubscribe the machine (a threaded BLAS call on tiny arrays
# stalls badly when the cores are busy).
THREADS := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1

FIRMWARE := firmware_bridge/firmware

.PHONY: setup run test test-slow lint typecheck imports pytest replay clean firmware firmware-test firmware-cross

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# torch first, pinned: the CPU build on this machine kind; an unpinned
	# resolver run would fetch a multi-GB CUDA build instead.
	$(BIN)/python -m pip install --quiet --disable-pip-version-check torch==2.13.0
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[all,dev]'
	@touch $(STAMP)

setup: $(STAMP)

## The main job on built-in defaults: a short res-dob-cbf training on PointGoal1
## with the paper's disturbances; prints where its curve and summary are.
run: setup
	$(THREADS) $(BIN)/resdob train --out runs/make-run --overwrite

## Quality gates + the bridge firmware (host library, C unit tests, cross build) + the test suite (slow tests excluded).
test: setup lint typecheck imports firmware-test firmware-cross pytest replay

## The bridge firmware's host library: the emulator's car side (no venv needed).
firmware:
	$(MAKE) -s -C $(FIRMWARE) host

## The firmware core's C unit tests.
firmware-test: firmware
	$(MAKE) -s -C $(FIRMWARE) test

## Cross build for the board (STM32G431; needs arm-none-eabi-gcc, which .ci/run installs).
firmware-cross:
	$(MAKE) -s -C $(FIRMWARE) cross

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: setup
	$(BIN)/mypy

imports: setup
	$(BIN)/lint-imports --no-cache

pytest: setup firmware
	$(THREADS) HYPOTHESIS_PROFILE=$${HYPOTHESIS_PROFILE:-ci} $(BIN)/python -m pytest -n 2 -m "not slow" --durations=15 $(PYTEST_ARGS)

## Replay the logged emulated-car runs in ci/logs and check the safety properties.
replay: setup
	@for f in ci/logs/*.mcap; do echo "replay --check $$f"; $(BIN)/resdob hil replay "$$f" --check > /dev/null || exit 1; done

## Tests marked slow (CI runs them when its time budget allows).
test-slow: setup
	$(THREADS) HYPOTHESIS_PROFILE=$${HYPOTHESIS_PROFILE:-ci} $(BIN)/python -m pytest -n 2 -m slow --durations=15 $(PYTEST_ARGS); \
	  rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests are marked slow"; else exit $$rc; fi

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis build *.egg-info $(FIRMWARE)/build
