# softcontact — the two commands a new user needs are `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install test fuzz demo bench lint clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest -q

# Mutation fuzzing of ingest: 1000 mutants per format (CSV, ROS 2 MCAP, JSON MCAP);
# prints the counts of tracebacks, warnings, bad exit codes, hangs and silent changes.
FUZZ_N ?= 1000
fuzz: install
	$(BIN)/python -m tests.fuzz.fuzz_run --n $(FUZZ_N)

demo: install
	$(BIN)/softcontact run sample_logs --labels sample_logs/labels.csv --out demo_out --force

# ARGS=--scale-only: only the row of 10 000 closings on every core; ARGS=--quick: a smoke run.
bench: install
	$(BIN)/python bench/bench.py $(ARGS)

lint: install
	$(BIN)/ruff check softcontact tests bench
	$(BIN)/ruff format --check softcontact tests bench

clean:
	rm -rf $(VENV) demo_out build *.egg-info .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
