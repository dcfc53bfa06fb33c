# `make` lists the targets. `make run` needs only the store's runtime (the `server` extra); `make
# test`, `make lint` and `make setup` install every extra in pyproject.toml (dev tools included).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
RUNTIME := $(VENV)/.runtime-installed
EVERYTHING := $(VENV)/.all-installed
# Every optional extra, read from pyproject.toml, so a new extra needs no edit here.
EXTRAS = $(shell $(PYTHON) -c "import tomllib; print(','.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']))")

# `make run PORT=8001 HOST=0.0.0.0`: set on the command line (a HOST in the environment is ignored).
HOST = 127.0.0.1
PORT = 8000
# `make test` runs on every core, then the tests that time a server against the clock alone.
PYTEST_WORKERS = auto

.DEFAULT_GOAL := help
.PHONY: help setup run test lint bench clean

help: ## list the targets
	@awk -F ':.*## ' '/^[a-z]+:.*## / {printf "  make %-6s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(RUNTIME): pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[server]'
	touch $@

$(EVERYTHING): pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[$(EXTRAS)]'
	touch $@ $(RUNTIME)

setup: $(EVERYTHING) ## install everything: runtime, dev tools and every extra
	@true

run: $(RUNTIME) ## serve the store on http://127.0.0.1:8000 (PORT=, HOST= to change; the server extra only)
	$(BIN)/priorstore serve --host $(HOST) --port $(PORT)

test: $(EVERYTHING) ## run the test suite (SQLite and PostgreSQL; PRIORSTORE_TEST_PG=skip for SQLite only)
	@$(BIN)/python tests/pg_ready.py
	@echo "make test: about 6 minutes on a quiet 2-core machine, 10 or more on a busy one (README, Quick start)"
	$(BIN)/pytest -n $(PYTEST_WORKERS) -m "not serial"
	$(BIN)/pytest -m serial

lint: $(EVERYTHING) ## ruff, mypy and the import contracts, as CI runs them
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports

bench: $(EVERYTHING) ## the benchmark table (bench/run.py, about 15 minutes)
	$(BIN)/python bench/run.py

clean: ## remove the virtualenv and ./data/
	rm -rf $(VENV) data
