# Set-up and the two everyday commands: `make book` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install book test benchmarks data clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

## Build the HTML book into _build/html, executing every chapter; warnings are errors.
book: $(STAMP)
	$(BIN)/jupyter-book build . --warningiserror --nitpick --keep-going

## Unit tests, ruff, every chapter under nbval, then the book build (-W -n) from those runs.
test: $(STAMP)
	$(BIN)/pytest

clean:
	rm -rf _build
