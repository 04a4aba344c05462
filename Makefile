# The two commands a newcomer needs (see README.md):
#   make demo   - the edge with the simulated robot and the console, talking over Zenoh
#   make test   - the whole test suite
# Both create (or reuse) the project virtual environment .venv from pyproject.toml.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test test-fast lint demo bench mutate clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,sim,record,foxglove]'
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy
	MUJOCO_GL=egl $(PY) -m pytest

test-fast: $(STAMP)
	$(PY) -m pytest -m "not slow"

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy

demo: $(STAMP)
	MUJOCO_GL=egl $(VENV)/bin/tetra demo

bench: $(STAMP)
	bash bench/run_all.sh

# Mutation testing of the safety path (not part of `make test`; the score and the survivors: docs/mutation.md).
mutate: $(STAMP)
	$(PY) -m pip install --quiet 'mutmut>=3.10,<4'
	$(VENV)/bin/mutmut run --max-children 2
	$(VENV)/bin/mutmut results

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache mutants
