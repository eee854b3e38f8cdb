# Deixis: `make run` starts the application, `make test` runs every test.
# Both create .venv and install what is missing first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: run test bench lint install system-deps clean

$(STAMP): pyproject.toml scripts/install-system-deps.sh
	@scripts/install-system-deps.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP)

system-deps:
	@scripts/install-system-deps.sh

run: $(STAMP)
	$(BIN)/deixis serve --host $(HOST) --port $(PORT)

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/deixis bench

lint: $(STAMP)
	$(BIN)/ruff check backend annotation_db sim tests
	$(BIN)/mypy backend annotation_db sim

clean:
	rm -rf $(VENV) .pytest_cache test-output
