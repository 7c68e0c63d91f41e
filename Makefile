# Top-level commands for a machine without ROS 2 (they also work beside a sourced ROS 2).
#   make setup   .venv with everything pinned in requirements.txt (idempotent)
#   make demo    the main job
#   make lint    ruff check + ruff format --check (ruff.toml)
#   make test    lint, then the whole suite (what .ci/run calls)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-stamp
# numba's cache (cache=True) is invalidated only by a change of the file that defines a kernel,
# not of the files whose compiled functions it calls (the closed loop's kernel calls pid.py's,
# pwm.py's, plant.py's...): a change of any model source clears the caches and recompiles
KERNELS := $(VENV)/.kernels-stamp
MODEL_SOURCES := $(wildcard src/pneumatic_rig_model/pneumatic_rig_model/*.py)

# DDS discovery stays on this host unless the caller says otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
ifeq ($(ROS_DISTRO),humble)
export ROS_LOCALHOST_ONLY ?= 1
endif

.PHONY: setup demo lint test bench soak clean clean-cache

setup: $(STAMP) $(KERNELS)

$(STAMP): requirements.txt src/pneumatic_rig_model/setup.py src/pneumatic_rig/setup.py
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -r requirements.txt
	$(VPY) -m pip install --quiet --no-deps -e src/pneumatic_rig_model -e src/pneumatic_rig
	touch $(STAMP)

$(KERNELS): $(STAMP) $(MODEL_SOURCES)
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
	@# compile every numba kernel into its cache (about 50 s), so that no first run, node
	@# process or test worker pays for it (src/pneumatic_rig/pneumatic_rig/runtime/warm_up.py)
	$(VPY) -m pneumatic_rig.runtime.warm_up
	touch $(KERNELS)

demo: setup
	$(VENV)/bin/pneumatic-rig demo

# ruff.toml: pyflakes, pycodestyle (99 columns), import order, bugbear, annotations
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# The wall-clock tests (several processes each) run alone after the parallel part: beside the
# other xdist worker (its own node processes, colcon builds) a step's overshoot grew from 4.3 to
# 6.2 % with the loop's latency, beyond what one busy core does (tested: they pass beside one).
test: lint
	$(VPY) -m pytest -m "not realtime"
	$(VPY) -m pytest -m realtime -n 0

bench: setup
	$(VPY) bench/run_all.py

# 10 minutes of the full loop in real time at 1 kHz with the recorder (bench/bench_soak.py --help)
soak: setup
	$(VPY) bench/bench_soak.py

clean-cache:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
	rm -f $(KERNELS)

clean: clean-cache
	rm -rf $(VENV) build install log out
