# Two commands for a fresh machine:  `make demo`  and  `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: venv demo test bench clean

$(BIN)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: an unpinned torch pulls a multi-GB CUDA build
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[test,panda,ray]"
	touch $@

venv: $(BIN)/.installed

demo: venv
	$(BIN)/autospec demo

test: venv
	$(BIN)/python -m pytest -n 2 tests

bench: venv
	$(BIN)/autospec bench

clean:
	rm -rf $(VENV) *.egg-info
