# nightbench: `make demo` runs the end-to-end job on the built-in synthetic world, `make test` the test suite.
# Both create .venv when missing and install everything in one pip call, so the resolver sees every pin.
PYTHON ?= python3
VENV ?= .venv
# torch 2.13.0 lies on this machine's disk as a CPU wheel; users with GPUs can pass e.g. TORCH_SPEC='torch>=2.1'.
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
# Test worker processes (pytest-xdist); each test file runs whole on one worker, the longest files first.
TEST_WORKERS ?= 2
STAMP := $(VENV)/.nightbench-installed

.PHONY: install demo test lint bench clean

$(STAMP): pyproject.toml Makefile scripts/install_system_packages.sh
	bash scripts/install_system_packages.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
	$(BIN)/python -m pip install -q "$(TORCH_SPEC)" -e ".[train,dist,zoo,dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/nightbench demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=15

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
