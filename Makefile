# The two commands a new user needs: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,cluster,bench]'
	# MAVProxy is the ground station the tests drive; its GUI dependencies are not needed.
	$(BIN)/pip install -q --no-deps MAVProxy==1.8.75
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/companion demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/pytest -n 2 -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/python bench/plan.py
	$(BIN)/python bench/sitl.py
	$(BIN)/python bench/loop.py
	$(BIN)/python bench/moving.py
	$(BIN)/python bench/avoid_decision.py
	$(BIN)/python bench/sweep.py
	$(BIN)/python bench/fence.py

clean:
	rm -rf $(VENV) build *.egg-info out
