# motionmesh: the two commands a new user types.
#   make demo   set up, generate box demonstrations, learn a model, summarise it
#   make test   set up, run the test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= demo_out

.PHONY: setup demo up test bench mutation clean viewer-driver

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/motionmesh demos generate --scenario box --count 5 --seed 0 --out $(OUT)/demos
	$(VENV)/bin/motionmesh learn --demos $(OUT)/demos --scenario box --robot hrp4 --out $(OUT)/box.mmm
	$(VENV)/bin/motionmesh model info $(OUT)/box.mmm
	$(VENV)/bin/motionmesh model plot $(OUT)/box.mmm --out $(OUT)/box_model.png

# The main job: the whole system on the simulated robot (learns, runs, writes runs/<date-time>/summary.json)
up: $(STAMP)
	$(VENV)/bin/motionmesh up --scenario box

# rerun's viewer renders headless on mesa's lavapipe Vulkan driver (the viewer tests screenshot
# it; they skip without it): installed from Debian's packages where we are root, else skipped.
viewer-driver:
	@ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1 || { command -v apt-get >/dev/null && \
		[ "$$(id -u)" = 0 ] && { apt-get update -qq && apt-get install -y -qq mesa-vulkan-drivers >/dev/null; } || \
		echo "note: no lavapipe Vulkan driver (apt-get install mesa-vulkan-drivers): the viewer tests will skip"; }

test: $(STAMP) viewer-driver
	$(PY) -m pytest -q

# Mutation testing of the safety filter, metrics, model file, backend lifecycle and importers
# (fast tests only; about 8 minutes on 2 cores); not part of `make test`.
MUTATION_REPORT ?= docs/testing/mutation-report.md
mutation: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,mutation]'
	$(PY) tests/mutation/run.py --out $(MUTATION_REPORT)

# Speed, measured side by side in one run (about 5 minutes on 2 cores); BENCH_OUT is the JSON.
BENCH_OUT ?= bench.json
bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	$(VENV)/bin/motionmesh bench --out $(BENCH_OUT)

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache mutants
