# Two commands on a fresh machine: `make demo` and `make test`. Both install into .venv when needed.
PYTHON ?= python3
VENV ?= .venv
TORCH_VERSION ?= 2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(TORCH_VERSION)

.PHONY: install demo test lint format bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, pinned: an unpinned torch pulls a multi-GB CUDA build on this machine class
	$(BIN)/python -m pip install -q torch==$(TORCH_VERSION)
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@

install: $(STAMP)

demo: install
	$(BIN)/vilam-viz demo

test: install
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check vilam_viz tests benchmarks
	$(BIN)/ruff format --check vilam_viz tests benchmarks
	$(BIN)/mypy

format: install
	$(BIN)/ruff format vilam_viz tests benchmarks
	$(BIN)/ruff check --fix vilam_viz tests benchmarks

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
