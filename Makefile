# Two entry points for a fresh machine: `make train` (main job) and `make test` (whole suite).
PYTHON ?= python3
# Python's default: bytecode caches (rltorch's modules, pytest's rewritten tests) are written and
# reused by every process a command starts; an environment that turns them off
# (PYTHONDONTWRITEBYTECODE) makes each cold interpreter and each test worker compile them again
unexport PYTHONDONTWRITEBYTECODE
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup train test test-fast docs lint reproduce bench bench-envs bench-learning bench-actor-critic clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e ".[test,slurm,docs]"
	touch $(STAMP)

setup: $(STAMP)

train: $(STAMP)
	$(PY) scripts/train.py $(ARGS)

# the whole suite on every core (pytest-xdist); the 20 slowest tests are printed
test: $(STAMP)
	$(PY) -m pytest tests -n auto --dist worksteal $(ARGS)

# everything not marked slow: about a minute
test-fast: $(STAMP)
	$(PY) -m pytest tests -n auto --dist worksteal -m "not slow" $(ARGS)

# the documentation site (docs/, mkdocs.yml) into site/; warnings (broken links, missing references) fail
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

lint: $(STAMP)
	$(VENV)/bin/ruff check .

reproduce: $(STAMP)
	$(PY) scripts/reproduce_lectures.py $(ARGS)

bench: $(STAMP)
	$(PY) scripts/bench_planning.py

bench-envs: $(STAMP)
	$(PY) scripts/bench_envs.py

bench-learning: $(STAMP)
	$(PY) -m pip install -q -c constraints.txt -e ".[bench]"
	$(PY) scripts/bench_learning.py

bench-actor-critic: $(STAMP)
	$(PY) -m pip install -q -c constraints.txt -e ".[bench]"
	$(PY) scripts/bench_actor_critic.py $(ARGS)

clean:
	rm -rf $(VENV)
