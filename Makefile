# Every target sets itself up on a fresh machine: a virtualenv in .venv with the project and its
# test extra at the exact versions tested (constraints.txt), plus the optional system slicer
# (CuraEngine) when we can install it, and OpEn's Rust NMPC solver for the bundled missions
# (cargo, release mode; built once per problem into the git-ignored .cache/open, a no-op
# afterwards; without cargo one line says so).
VENV ?= .venv
PY := $(VENV)/bin/python
BIN := $(VENV)/bin

.PHONY: setup open-solver demo paper plan test lint bench clean

setup: $(VENV)/.installed open-solver

$(VENV)/.installed: pyproject.toml constraints.txt scripts/install-system-deps.sh
	bash scripts/install-system-deps.sh
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test]'
	touch $@

open-solver: $(VENV)/.installed
	$(PY) -m groundstation.control.open_build missions/*.toml

demo: setup
	$(BIN)/groundstation run missions/quick_demo.toml

# the paper's mission as a benchmark: one JSON line (chunks, tip p95, markers outside their
# chunk, real-time factor, errors); exit 0 only when issue 21's targets are met
paper: setup
	$(PY) benchmarks/paper.py missions/paper_rectangle.toml --timeout 900

plan: setup
	$(BIN)/groundstation plan missions/paper_rectangle.toml --out out/paper_rectangle

# two workers (pytest-xdist), one test file each at a time: a file's module fixtures (one
# shared demo flight) run once. Strict lockstep lets two flights share the two cores; the
# flight tests are flown again under CPU burners by .ci/run.
test: setup lint
	$(BIN)/pytest -q -n 2 --dist loadfile

lint: setup
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/mypy

bench: setup
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) out runs .pytest_cache .ruff_cache
