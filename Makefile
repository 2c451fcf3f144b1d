# densesumo — `make demo` and `make test` are the two commands of the quick start.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-slow test-all lint nets bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $(STAMP)

demo: setup
	$(BIN)/densesumo demo

test: setup
	$(BIN)/python -m pytest -m "not slow"

test-slow: setup
	$(BIN)/python -m pytest -m slow

test-all: setup
	$(BIN)/python -m pytest -m "slow or not slow"

lint: setup
	$(BIN)/ruff check densesumo training tools tests

nets: setup
	$(BIN)/python tools/make_net.py --lanes 2 --out sumo_nets
	$(BIN)/python tools/make_net.py --lanes 3 --out sumo_nets
	$(BIN)/python tools/make_net.py --lanes 2 --copies 16 --out sumo_nets
	$(BIN)/python tools/make_net.py --lanes 3 --copies 16 --out sumo_nets

bench: setup
	$(BIN)/python tools/bench_env.py

clean:
	rm -rf $(VENV) build *.egg-info
