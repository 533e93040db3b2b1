SHELL := /bin/bash
PYTHON ?= .venv/bin/python
LINT_PATHS = sb3_hmp/ tests/ scripts/
# Small networks on CPU: one thread is ~7x faster than two on a 2-core box (docs/performance.md).
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export MUJOCO_GL ?= egl
export PYTHONHASHSEED ?= 0

# Benchmark overrides (rl-zoo layout under logs/)
SEEDS ?= 0 1 2
STEPS ?=
JOBS ?= 1
TASKS ?=

.PHONY: install test pytest test-slow lint format check-codestyle type commit-checks clean train-demo \
	bench-update bench-envs soak benchmark-dmc benchmark-anymal benchmark-metaworld benchmark-fig3 benchmark-fig4 \
	benchmark-fig5 benchmark-fig7 benchmark-hoof plots

# The CPU build of torch is installed first, so the torch range in setup.cfg adds nothing (a CUDA build is several GB).
install:
	python3 -m venv .venv
	.venv/bin/pip install --upgrade pip
	.venv/bin/pip install "torch==2.13.0"
	.venv/bin/pip install -e ".[all,tests]"

pytest:
	$(PYTHON) -m pytest -x -q --timeout=900 tests/

test: install pytest

test-slow:
	$(PYTHON) -m pytest -q -m slow tests/

lint:
	$(PYTHON) -m ruff check $(LINT_PATHS)

format:
	$(PYTHON) -m ruff check --select I --fix $(LINT_PATHS)
	$(PYTHON) -m ruff format $(LINT_PATHS)

check-codestyle:
	$(PYTHON) -m ruff check --select I $(LINT_PATHS)
	$(PYTHON) -m ruff format --check $(LINT_PATHS)

type:
	$(PYTHON) -m mypy sb3_hmp/

commit-checks: format type lint

train-demo:
	$(PYTHON) scripts/train_demo.py

bench-update:
	$(PYTHON) scripts/bench_update.py

bench-envs:
	$(PYTHON) scripts/bench_envs.py

soak:
	$(PYTHON) scripts/soak.py

clean:
	rm -rf .pytest_cache .mypy_cache .ruff_cache build dist *.egg-info
	find . -name __pycache__ -prune -exec rm -rf {} +
