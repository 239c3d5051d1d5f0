# One-command set-up on a fresh Python 3.11 machine without ROS: a local venv with everything pinned.
# `make demo` = set up + run the demo; `make test` = set up + lint + the whole test suite.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

$(STAMP): requirements.txt setup.py
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24"
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m splatblox_ros.tools.compile_kernels  # numba's cache, so no node's first scan is a compile
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/splatblox-demo --out demo_output

lint: setup
	$(BIN)/ruff check splatblox_ros test launch

# Two passes: the bulk in parallel on both cores, then the tests that time a whole node graph
# (marked `serial`) alone, so their rates and latencies are not measured against the other worker.
test: lint
	$(BIN)/python -m pytest -n 2 -m "not serial" $(PYTEST_ARGS)
	$(BIN)/python -m pytest -m serial $(PYTEST_ARGS)

# Benchmarks whose data are absent (frame.*: the KITTI frames in ../shared/data) are listed as skipped;
# `make bench BENCH_ARGS="--data DIR"` points them at KITTI object data elsewhere.
bench: setup
	$(BIN)/splatblox-bench --json bench_results.json $(BENCH_ARGS)

clean:
	rm -rf $(VENV) build install log *.egg-info
