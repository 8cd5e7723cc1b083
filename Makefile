# `make demo`: set up .venv and run both case studies (figures + summary tables in out/).
# `make test`: set up .venv and run the test suite.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/hydroftc run case1 --out out/case1
	$(BIN)/hydroftc run case2 --out out/case2

# one worker per core, a test file per worker (its module fixtures run once)
test: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_plant.py
	$(BIN)/python benchmarks/bench_closed_loop.py

clean:
	rm -rf out .pytest_cache
