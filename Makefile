# Every target creates .venv on first use and installs the project into it: `make demo` deformap
# alone (what the demo runs), `make test` and `make bench` also the extras their tests and
# benchmarks import (pytest, hypothesis, evo, faiss-cpu, dask). Each install has its own stamp.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
BASE_STAMP := $(VENV)/.installed-base

.PHONY: demo test bench clean

$(BASE_STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	touch $(BASE_STAMP)

$(STAMP): $(BASE_STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,bench,dask]"
	touch $(STAMP)

demo: $(BASE_STAMP)
	$(BIN)/deformap demo --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/deformap bench --build out/bench --data synthetic
	$(BIN)/deformap bench --run out/bench --resume

clean:
	rm -rf $(VENV) out
