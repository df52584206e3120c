# flexrobot: `make demo` runs the main job, `make test` the suite; both set up .venv when needed.
SHELL := /bin/bash
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.flexrobot-setup
PIP := $(BIN)/python -m pip --disable-pip-version-check -q
UV_VERSION := 0.13.15

.PHONY: setup test test-fast demo lint bench review-shot clean

setup: $(STAMP)

# Rebuilt only when the pins or the packaging change, so a second `make setup` takes seconds.
$(STAMP): requirements.txt setup.py setup.cfg package.xml $(wildcard config/*.yaml)
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else "flexrobot needs Python 3.11, found " + sys.version.split()[0])'
	@echo "setting up $(VENV): a Python 3.11 venv, the pinned wheels, then every numba kernel (about 1.5 min on 2 cores)"
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@# uv fetches and installs the pinned wheels in parallel (about 26 s from an empty cache against pip's 100 s);
	@# pip installs them when uv cannot be had or fails
	$(PIP) install uv==$(UV_VERSION) && $(BIN)/uv pip install -q --compile-bytecode --python $(BIN)/python \
		-r requirements.txt || $(PIP) install -r requirements.txt
	$(PIP) install --no-deps --no-build-isolation -e .
	@# PEP 660 editable wheels leave data_files out: put the ament marker, package.xml and config in share/.
	$(BIN)/python setup.py -q install_data --install-dir $(VENV) --force
	@rm -rf build
	@# compile every numba kernel path now (into numba's cache), so no later command compiles by surprise
	$(BIN)/python -m flexrobot_sim.kernels
	@touch $(STAMP)
	@echo "flexrobot is set up in $(BIN), which is not on PATH: 'source $(BIN)/activate', or run $(BIN)/flexrobot"

lint: setup
	$(BIN)/ruff check .

# Two pytest-xdist workers (this machine's cores), whole test files per worker (their module-scoped
# ROS graphs and runs are set up once); each worker has its own DDS domains (test/ros_helpers.py).
TEST_JOBS ?= 2

test: setup lint
	$(BIN)/python -m pytest -q -p no:cacheprovider -n $(TEST_JOBS) --dist loadfile test

# The quick loop while editing (under 2 minutes): no ROS graph, no long run (markers in setup.cfg).
test-fast: setup
	$(BIN)/python -m pytest -q -p no:cacheprovider -m "not slow and not ros" test

# The demo regenerates out/study from scratch (the study refuses to overwrite a foreign directory).
demo: setup
	rm -rf out/study
	$(BIN)/flexrobot study -o out/study

# A headless screenshot of the default run's recording (needs Debian's mesa-vulkan-drivers).
review-shot: setup
	@dpkg -s mesa-vulkan-drivers >/dev/null 2>&1 || { apt-get update && apt-get install -y mesa-vulkan-drivers; }
	mkdir -p out
	$(BIN)/flexrobot simulate -o out/run.mcap
	$(BIN)/flexrobot review out/run.mcap -o out/review.rrd --screenshot out/review.png

bench: setup
	for b in benchmarks/*_bench.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf out build *.egg-info
