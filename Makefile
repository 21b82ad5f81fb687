# Every target sets itself up on a fresh machine: a virtualenv in .venv with the project and its
# test extra at the exact versions tested (constraints.txt), plus the optional system slicer
# (CuraEngine) when we can install it.
VENV ?= .venv
PY := $(VENV)/bin/python
BIN := $(VENV)/bin

.PHONY: setup demo paper plan test lint bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml constraints.txt scripts/install-system-deps.sh
	bash scripts/install-system-deps.sh
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test]'
	touch $@

demo: setup
	$(BIN)/groundstation run missions/quick_demo.toml

paper: setup
	$(BIN)/groundstation run missions/paper_rectangle.toml

plan: setup
	$(BIN)/groundstation plan missions/paper_rectangle.toml --out out/paper_rectangle

test: setup lint
	$(BIN)/pytest -q

lint: setup
	$(BIN)/ruff check .
	$(BIN)/lint-imports

bench: setup
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) out runs .pytest_cache .ruff_cache
