# Two commands (README): `make run` and `make test`. Both create .venv when missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/swarm run scenarios/paper_3robots.yaml

test: $(STAMP)
	$(BIN)/ruff check swarm agents sim_world tests
	$(BIN)/python -m pytest -q tests

bench: $(STAMP)
	$(BIN)/swarm bench core

clean:
	rm -rf $(VENV) runs .pytest_cache
