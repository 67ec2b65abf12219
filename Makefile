# Skylane: the two commands are `make demo` and `make test`. Both install what they need first.
VENV := .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?=

.PHONY: install demo test test-fast lint schemas bench up clean

install:
	@bash scripts/dev-install.sh

demo: install
	$(PY) -m skylane.cli demo

test: install
	$(PY) -m skylane.schemas.export --check
	$(VENV)/bin/ruff check .
	$(PY) -m pytest $(PYTEST_ARGS)

test-fast: install
	$(PY) -m pytest -m "not slow" $(PYTEST_ARGS)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

schemas: install
	$(PY) -m skylane.schemas.export

bench: install
	$(PY) bench/bus.py

up: install
	$(VENV)/bin/skylane up

clean:
	rm -rf runs .pytest_cache .ruff_cache
