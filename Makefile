# prism-ecu developer entry points. Every target bootstraps .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint unit bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

## demo: the main job on the embedded default scenario
demo: $(STAMP)
	$(BIN)/prism-ecu demo

## test: lint, then the whole test suite (CI runs exactly this)
test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/pytest

## bench: accuracy benchmark of the offline pipeline (prints the table)
bench: $(STAMP)
	$(BIN)/python benchmarks/accuracy.py

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache
