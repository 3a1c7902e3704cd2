# `make train` and `make test` work on a fresh machine with Python 3.11: they create
# .venv when it is missing and install the package (with its test extras) into it.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: train test test-gpu video-deps bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $(STAMP)

# The main job: AGPO (iforest) on the maze, 3 vmapped seeds (one seed alone often misses the goal).
ARGS ?= --seeds 3

train: $(STAMP)
	$(BIN)/python -m agpo_jax.train $(ARGS)

# Tests run in TEST_WORKERS processes (pytest-xdist): most of the suite's time is XLA
# compiles, which use one core each, so 2 workers on CI's 2 cores nearly halve it.
# They share one compilation cache (tests/conftest.py), take the longest tests first and
# steal work from each other at the end. TEST_WORKERS=0 runs it in one process.
# On a CPU the suite compiles at XLA's optimisation level 0, which halves it;
# AGPO_TEST_XLA_OPT=default compiles everything at the default.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal $(PYTEST_ARGS)

test-gpu: $(STAMP)
	$(BIN)/python -m pytest -q -m gpu

# Videos (python -m agpo_jax.play RUN --video out.mp4): MuJoCo's renderer needs an OpenGL
# context (EGL where the machine has it, else OSMesa: MUJOCO_GL=osmesa) and mp4 needs an
# ffmpeg: the imageio-ffmpeg wheel's (no root needed), and EGL/OSMesa from Debian's packages
# where apt can install them. .gif needs no ffmpeg; Brax's .html viewer neither.
video-deps: $(STAMP)
	$(BIN)/python -m pip install -q -e ".[test,video]"
	(apt-get update -q && apt-get install -y -q libosmesa6 libegl1) || \
	  (sudo apt-get update -q && sudo apt-get install -y -q libosmesa6 libegl1) || \
	  echo "video-deps: apt could not install EGL/OSMesa here; the renderer uses what the machine has"

clean:
	rm -rf $(VENV) runs .pytest_cache
