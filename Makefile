# Quick start: `make demo` runs the main job, `make test` runs the tests.
# Both create ./.venv and install the project into it on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

COMPILED := $(VENV)/.compiled

.PHONY: demo test test-sitl lint bench clean compiled

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/pip install --quiet --no-deps 'MAVProxy==1.8.75'  # headless: without its GUI/3D requirements
	touch $(STAMP)

# The simulator's hot modules compiled with mypyc (vehicle_sim/compiled.py; ~40 s, redone when a
# simulator or wire source changes; without a C compiler it says so and the simulator runs from source).
$(COMPILED): $(STAMP) $(wildcard vehicle_sim/*.py vehicle_sim/*/*.py mavwire/*.py)
	$(BIN)/python tools/build_compiled.py
	touch $(COMPILED)

compiled: $(STAMP)
	$(BIN)/python tools/build_compiled.py --force

demo: $(STAMP) $(COMPILED)
	$(BIN)/gcs demo

test: $(STAMP) $(COMPILED)
	$(BIN)/python -m pytest -n 2 -q

# Real ArduCopter SITL (README "Flying real SITL"): ARDUPILOT_SITL_BIN=.../build/sitl/bin/arducopter;
# SITL_SPEEDUPS=1,3 (default) the speedups each scenario flies at. Skipped, with the reason, without it.
# Real PX4 v1.14.3 SIH: PX4_SITL_TREE=... (built by tools/sitl/build_px4.sh); PX4_SITL_SPEEDUPS=3 (default).
test-sitl: $(STAMP)
	$(BIN)/python -m pytest -m sitl -q tests/sitl

lint: $(STAMP)
	$(BIN)/ruff check
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/controller.py

clean:
	if [ -x $(BIN)/python ]; then $(BIN)/python tools/build_compiled.py --clean; fi
	rm -rf $(VENV) build
