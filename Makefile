# Two commands on a fresh clone with only python3: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Small dense linear algebra: BLAS threads only add overhead (and contention on 2 cores).
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: demo test bench install clean golden mutate

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/secest reproduce --out results

test: $(STAMP)
	$(PY) -m pytest

$(VENV)/.bench-installed: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $@

bench: $(VENV)/.bench-installed
	$(PY) -m bench

# Regenerate the pinned results in tests/golden/ (docs/testing.md): a few minutes.
golden: $(STAMP)
	$(PY) -m tests.golden --write

# Mutation testing of the core modules, outside `make test` (docs/testing.md). One module at a
# time: make mutate MUTANTS='secest.decoders.certificate*'  (MUTATE_JOBS=2 only on a quiet machine)
MUTATE_JOBS ?= 1
$(VENV)/.mutate-installed: $(STAMP)
	$(PY) -m pip install --quiet -e '.[mutate]'
	touch $@

mutate: $(VENV)/.mutate-installed
	nice -n 15 $(VENV)/bin/mutmut run --max-children $(MUTATE_JOBS) $(MUTANTS)
	$(PY) -m tests.mutation_score

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache
