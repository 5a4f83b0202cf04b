# Quick start: `make demo` runs auvlog end to end on sample_logs/, `make test` runs the test suite.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "need $(PY) on PATH (or: make PY=python3 ...)"; exit 1; }
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[dev]"
	$(BIN)/python -c "from auvlog.precompile import compile_kernels; compile_kernels(lambda step: print('compiling numba kernels:', step))"
	touch $(STAMP)

.PHONY: install demo test lint bench
install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m auvlog_cli.demo

test: $(STAMP)
	$(BIN)/ruff check auvlog cli tests benchmarks
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -n 2 --dist loadfile

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b; done
