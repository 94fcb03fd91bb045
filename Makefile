# spin_att: `make test` and `make demo` do all set-up on a fresh clone (idempotent).
#
#   make setup   venv + pinned requirements + editable spin_att_nodes + colcon build of src/ and vendor/ into ros2_ws/
#                + the compiled kernels built ahead of time + the sources' bytecode
#   make lint    setup, then ruff (lint) and mypy (types) with the settings in pyproject.toml
#   make test    setup, lint, then the whole test suite (DDS on loopback, workspace environment set)
#   make demo    setup, then the main job (see DEMO below)
#   make faults  setup, then the fault-injection suite at 4x its make-test size; prints its counts
#   make bench   setup, then the benchmark (spin_att_nodes.bench): realtime factors, bench/results.json
#
# Each set-up step is a stamp file that depends on its inputs, so a second run does nothing.
SHELL := /bin/bash
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
# One BLAS thread: the attitude batch's many small solves gain nothing from threads, and on a
# 2-core box OpenBLAS threads double its CPU time (60 s bag: 10.4 s -> 5.9 s user, same wall).
test faults demo bench: export OPENBLAS_NUM_THREADS ?= 1
PYTHON ?= python3
VENV := .venv
VPY := $(CURDIR)/$(VENV)/bin/python
PIP := $(VPY) -m pip --quiet --disable-pip-version-check
WS := ros2_ws
PYTEST_ARGS ?=

REQ_STAMP := $(VENV)/.requirements-installed
DEV_STAMP := $(VENV)/.editable-installed
CLI := $(VENV)/bin/spin-att
BUILD_STAMP := $(WS)/install/.colcon-built
MSG_FILES := $(wildcard src/spin_att_msgs/msg/*.msg)
# tf2_msgs is not among the ROS wheels on the package index: built from vendor/ (upstream's files).
VENDOR_FILES := $(wildcard vendor/tf2_msgs/*/*.msg vendor/tf2_msgs/*/*.srv vendor/tf2_msgs/*/*.action) \
	vendor/tf2_msgs/CMakeLists.txt vendor/tf2_msgs/package.xml
# Python code runs from the editable install (src/), so only what colcon installs besides it counts.
NODE_SOURCES := $(wildcard src/spin_att_nodes/config/* src/spin_att_nodes/launch/*) \
	src/spin_att_nodes/setup.py src/spin_att_nodes/setup.cfg src/spin_att_nodes/package.xml

# The workspace environment (PYTHONPATH, LD_LIBRARY_PATH, AMENT_PREFIX_PATH) for rclpy processes.
ROSENV = eval "$$($(VPY) -m spin_att_nodes.rosenv)"

.PHONY: setup lint test faults demo bench clean

$(VPY):
	$(PYTHON) -m venv $(VENV)

$(REQ_STAMP): requirements.txt | $(VPY)
	$(PIP) install -r requirements.txt
	touch $@

$(DEV_STAMP): src/spin_att_nodes/setup.py src/spin_att_nodes/setup.cfg $(REQ_STAMP)
	$(PIP) install --no-deps --no-build-isolation -e src/spin_att_nodes
	touch $@

# setup.cfg sends console scripts to $base/lib/spin_att_nodes (what ament_python needs); link
# the CLI into the venv's bin so `.venv/bin/spin-att` works from anywhere (the link follows
# reinstalls, so it is made once: order-only prerequisite).
$(CLI): | $(DEV_STAMP)
	ln -sfn ../lib/spin_att_nodes/spin-att $@

$(BUILD_STAMP): $(MSG_FILES) src/spin_att_msgs/CMakeLists.txt src/spin_att_msgs/package.xml \
		$(VENDOR_FILES) $(NODE_SOURCES) $(REQ_STAMP)
	mkdir -p $(WS) && cd $(WS) && PATH=$(CURDIR)/$(VENV)/bin:$$PATH AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) \
		CMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) $(VPY) -m colcon build --base-paths ../src ../vendor \
		--event-handlers console_cohesion- summary- status- \
		--cmake-args -DPython3_EXECUTABLE=$(VPY) -DBUILD_TESTING=OFF > /dev/null 2>&1 \
		|| { cat log/latest_build/*/stdout_stderr.log; exit 1; }
	touch $@

# The sources are byte-compiled (incrementally: only changed files) on every set-up: the package
# runs from src/ (the editable install), where no installer writes bytecode, and a shell with
# PYTHONDONTWRITEBYTECODE=1 (this project's CI machine has it) never writes it on import, so
# every process compiled every module it imported: 0.13-0.15 CPU s of the imports of `process`
# and `graph`, before their first message (2026-12-18).
# The pipeline's compiled kernels, built ahead of time for this CPU (spin_att_nodes/aot.py, numba.pycc
# and the C compiler): a process then loads them in ~1 ms instead of importing numba and loading its
# cache (0.6-0.9 CPU s per process). Without a C compiler the build fails with one line and
# everything runs on numba's JIT (the stamp is made either way: a failed build is not retried until
# its sources change).
AOT_STAMP := $(VENV)/.aot-built
PKG := src/spin_att_nodes/spin_att_nodes
AOT_SOURCES := $(PKG)/aot.py $(PKG)/gnss/bank_taps.py $(PKG)/gnss/kernels.py $(PKG)/attitude/kernels.py \
	$(PKG)/attitude/mag_hci_kernels.py $(PKG)/attitude/dynamics.py $(PKG)/attitude/pattern.py
$(AOT_STAMP): $(AOT_SOURCES) $(REQ_STAMP) $(DEV_STAMP)
	$(VPY) -m spin_att_nodes.aot build || echo "make: the kernels run on numba's JIT (ahead-of-time build failed)"
	touch $@

setup: $(REQ_STAMP) $(DEV_STAMP) $(CLI) $(BUILD_STAMP) $(AOT_STAMP)
	@$(VPY) -m compileall -q src/spin_att_nodes/spin_att_nodes

# mypy runs with the venv's python, so rclpy, numpy and the stubs in requirements.txt resolve.
lint: setup
	$(VPY) -m ruff check --no-cache .
	$(VPY) -m mypy

test: setup lint
	$(ROSENV) && $(VPY) -m pytest -q -p no:cacheprovider --timeout=300 tests $(PYTEST_ARGS)

# ---- FAULTS: tests/faults (also part of make test) with SPIN_ATT_FAULTS_SCALE=4: more truncation
# offsets, byte-flip seeds, corruption kinds, signal timings and fuzzing examples. The last line
# is the tally: cases, clear errors, complete outputs, tracebacks, hangs, silent losses,
# unfinalized outputs. ----
faults: setup
	$(ROSENV) && SPIN_ATT_FAULTS_SCALE=4 CI=true $(VPY) -m pytest -q -p no:cacheprovider --timeout=900 \
		tests/faults $(PYTEST_ARGS)

# ---- DEMO: the main job (workstream F): simulate the default flight (cached), run the node graph
# on it (one OS process per node), write the flight report, print the summary. ----
DEMO_BAG ?= bags/cache/mica_realistic_60s
DEMO_OUT ?= out/demo
demo: setup
	$(VPY) -c "from spin_att_nodes.sim.simulate import ensure_default_bag; ensure_default_bag('$(DEMO_BAG)')"
	rm -rf $(DEMO_OUT) && mkdir -p $(DEMO_OUT)
	$(ROSENV) && $(CLI) graph $(DEMO_BAG) $(DEMO_OUT)/bag --drop-raw
	$(CLI) report $(DEMO_OUT)/bag --out $(DEMO_OUT)
	@echo "make demo: figures and summary.json in $(DEMO_OUT)/, processed bag in $(DEMO_OUT)/bag"
# ---- end DEMO ----

# ---- BENCH (workstream F): the one place speed is measured; writes bench/results.json ----
bench: setup
	$(ROSENV) && $(VPY) -m spin_att_nodes.bench
# ---- end BENCH ----

clean:
	rm -rf $(VENV) $(WS)/build $(WS)/install $(WS)/log out $(PKG)/_aot
