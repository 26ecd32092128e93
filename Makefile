# Two commands (README): `make run` and `make test`. Both create .venv when missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench bench-all clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/swarm run scenarios/paper_3robots.yaml

test: $(STAMP)
	$(BIN)/ruff check swarm agents sim_world tests
	$(BIN)/mypy
	# the pure tests on both cores (a file per worker), then what spawns processes, opens zenoh
	# sessions or reads measured CPU time, alone (pyproject.toml: markers)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m 'not integration and not serial' tests
	$(BIN)/python -m pytest -q -m 'integration or serial' tests

bench: $(STAMP)
	$(BIN)/swarm bench core

# every experiment of docs/RESULTS.md, with the trial counts used there (about 2 h here)
bench-all: $(STAMP)
	$(BIN)/swarm bench accuracy --trials 10 --scenarios paper_3robots,realistic,three_aps
	$(BIN)/swarm bench accuracy --trials 6 --scenarios paper_3robots --ticks 1800 --variants ours,paper
	$(BIN)/swarm bench accuracy --trials 2 --scenarios scale_6x5_10robots --ticks 1800 --variants ours
	$(BIN)/swarm bench accuracy --trials 10 --scenarios paper_3robots --variants ours,source_seek,explore
	$(BIN)/swarm bench accuracy --trials 10 --scenarios paper_3robots --ticks 1800 --variants ours,explore
	$(BIN)/swarm bench accuracy --trials 6 --scenarios multiroom --variants ours,paper,explore
	$(BIN)/swarm bench accuracy --trials 10 --scenarios realistic --variants ours,paper
	$(BIN)/swarm bench relative --trials 5 --variants ours,paper
	$(BIN)/swarm bench calibration --trials 10 --variants ours
	$(BIN)/swarm bench ap --trials 10
	$(BIN)/swarm bench rendezvous --trials 5
	$(BIN)/swarm bench scalability
	$(BIN)/swarm bench real
	$(BIN)/swarm bench ros2 --trials 3

clean:
	rm -rf $(VENV) runs .pytest_cache
