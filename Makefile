# Two commands do everything on a fresh machine:
#   make demo   - create .venv, install fuzzc with its dev extras, run the main job
#   make test   - run the test suite in that .venv (creating it first if needed)
#   make fuzz   - the property tests only, randomised, 2000 examples each (FUZZ_EXAMPLES=N)
# TORCH pins the CPU wheel that lies on the project machines; elsewhere `make demo TORCH=torch`.
PYTHON ?= python3
VENV ?= .venv
TORCH ?= torch==2.13.0
BIN := $(VENV)/bin

.PHONY: install demo test fuzz lint bench

$(BIN)/fuzzc: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "$(TORCH)" -e ".[dev]"
	touch $(BIN)/fuzzc

install: $(BIN)/fuzzc

demo: install
	bash examples/demo.sh $(BIN)

test: install
	$(BIN)/python -m pytest

# CI replays derandomised examples; this explores new ones. A failure is saved in .hypothesis/
# and replayed first on the next run, until it is fixed.
FUZZ_EXAMPLES ?= 2000
fuzz: install
	FUZZC_HYPOTHESIS=fuzz FUZZC_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(BIN)/python -m pytest -m hypothesis

lint: install
	$(BIN)/ruff check fuzzc agents tests benchmarks
	$(BIN)/ruff format --check fuzzc agents tests benchmarks

bench: install
	$(BIN)/python benchmarks/bench_compile.py
	$(BIN)/python benchmarks/bench_eval.py
