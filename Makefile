# The two commands a newcomer needs: `make demo` and `make test`. Both run the idempotent setup.
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export LP_NUM_THREADS ?= 1

.PHONY: setup demo test lint bench clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/bin/hwm demo

test: setup lint
	$(PY) -m pytest

lint: setup
	$(VENV)/bin/ruff check .

bench: setup
	$(PY) benchmarks/run.py

clean:
	rm -rf runs .pytest_cache .ruff_cache
