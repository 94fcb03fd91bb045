# spin_att: `make test` and `make demo` do all set-up on a fresh clone (idempotent).
SHELL := /bin/bash
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
SETUP_STAMP := $(VENV)/.requirements-installed

.PHONY: setup test demo bench clean

$(SETUP_STAMP): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(VPY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e src/spin_att_nodes
	touch $@

setup: $(SETUP_STAMP)

test: setup
	$(VPY) -m pytest -q tests

clean:
	rm -rf $(VENV) ros2_ws/build ros2_ws/install ros2_ws/log out
