# seeme_ros developer entry points. `make setup` is idempotent; `make test` and `make demo` run it when needed.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
# DDS traffic stays on this machine: tests, demo and benchmarks only talk over loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
STAMP := $(VENV)/.seeme-setup-stamp
MSG_STAMP := $(VENV)/.seeme-msgs-stamp

.PHONY: setup test lint demo bench clean

setup: $(STAMP)

$(VENV)/bin/python:
	@command -v $(PYTHON) >/dev/null || { echo "$(PYTHON) not found: seeme_ros needs Python 3.11 (the ROS 2 Jazzy wheels are cp311)"; exit 1; }
	$(PYTHON) -m venv $(VENV)

$(VENV)/.seeme-deps-stamp: requirements.txt constraints.txt | $(VENV)/bin/python
	bash tools/system_deps.sh
	$(PY) -m pip install -q --disable-pip-version-check --upgrade pip
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt -c constraints.txt
	touch $@

$(MSG_STAMP): $(VENV)/.seeme-deps-stamp $(wildcard msg_schemas/msg/*.msg) msg_schemas/CMakeLists.txt msg_schemas/package.xml \
		$(wildcard msg_vendor/tf2_msgs/msg/*.msg) msg_vendor/tf2_msgs/CMakeLists.txt msg_vendor/tf2_msgs/package.xml
	$(PY) tools/build_msgs.py
	touch $@

$(STAMP): $(MSG_STAMP) setup.py setup.cfg package.xml
	bash tools/system_deps.sh
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(PY) -c "from seeme_msgs.msg import SmplParams, InteracteeBody, WearerEstimate; from tf2_msgs.msg import TFMessage; import rclpy, torch, open3d"
	touch $@
	@echo "setup: done ($(VENV))"

lint: setup
	$(VENV)/bin/ruff check seeme_ros test tools setup.py

test: setup
	$(VENV)/bin/ruff check seeme_ros test tools setup.py
	$(PY) -m pytest test

demo: setup
	$(VENV)/bin/seeme-demo

bench: setup
	$(VENV)/bin/seeme-bench live

clean:
	rm -rf build $(VENV) *.egg-info
