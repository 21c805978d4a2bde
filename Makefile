# The two commands a newcomer needs: `make demo` and `make test`. Both run the idempotent setup.
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export LP_NUM_THREADS ?= 1

.PHONY: setup demo test lint bench clean check-lerobot setup-libero test-libero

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

# Read a fresh 3-episode dataset with LeRobot's own loader, in its own environment (docs/data.md).
LEROBOT_VENV ?= runs/lerobot-venv
LEROBOT_DATA ?= runs/lerobot-check/short-3
check-lerobot: setup
	@LEROBOT_VENV=$(LEROBOT_VENV) bash scripts/setup_lerobot.sh
	$(VENV)/bin/hwm data generate --out $(LEROBOT_DATA) --tasks short --episodes 3
	$(PY) scripts/check_lerobot.py reference $(LEROBOT_DATA)
	$(LEROBOT_VENV)/bin/python scripts/check_lerobot.py check $(LEROBOT_DATA)

# Real LIBERO scenes (docs/libero.md) in their own venv; never part of `make setup`.
LIBERO_VENV ?= .venv-libero
setup-libero:
	@LIBERO_VENV=$(LIBERO_VENV) bash scripts/setup_libero.sh

test-libero: setup-libero
	$(LIBERO_VENV)/bin/python -m pytest -q -m libero tests/sim/libero

clean:
	rm -rf runs .pytest_cache .ruff_cache
