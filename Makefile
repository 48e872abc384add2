# The two ways to start: `make run` (the main job) and `make test` (lint + the whole test
# suite, what CI runs). `make test-fast` skips the Exudyn and slow tests (a quick check while
# editing). All create .venv if it is absent and install the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run bench test test-fast lint install clean mutation mutation-sample

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,sweep]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/flexlink crosscheck --out results/crosscheck

bench: $(STAMP)
	$(BIN)/flexlink bench --out results/bench

lint: $(STAMP)
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not exudyn and not slow"

# Mutation testing of the physics modules (not CI: hours for all ~10 000 mutants on 2 cores).
# MUTANTS restricts the run to mutant names (globs), e.g. MUTANTS='native_model.control.*'.
MUTANTS ?=
mutation: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,sweep,mutation]'
	rm -rf mutants/tests mutants/mutmut-stats.json
	nice -n 19 $(BIN)/mutmut run --max-children 1 $(MUTANTS)
	$(BIN)/python tools/mutation_report.py

# The same in a seeded random order (tools/mutation_sample.py): stopped early (Ctrl-C), the
# mutants decided are a uniform random sample per module; the report gives its interval.
SEED ?= 17
mutation-sample: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,sweep,mutation]'
	rm -rf mutants/tests mutants/mutmut-stats.json
	-nice -n 19 $(BIN)/python tools/mutation_sample.py --seed $(SEED)
	$(BIN)/python tools/mutation_report.py

clean:
	rm -rf $(VENV) results mutants
