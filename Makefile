# The two commands of the README: `make demo` (the main job) and `make test` (lint, format check
# and the whole suite; .ci/run calls it). `make check`: lint, format check and the fast tests
# (no `ros` and no `slow` marker, see pytest.ini), about 3 minutes on a 2-core CPU.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test check lint setup clean

setup: $(STAMP)

# The interface packages without a wheel (tf2_msgs, vision_msgs, object_recognition_msgs,
# moveit_msgs subset) are built from revealnet_ros/interfaces into the venv once (about 40 s on
# 2 cores; skipped while they import and their files are unchanged).
INTERFACE_FILES := $(wildcard revealnet_ros/interfaces/*.py revealnet_ros/interfaces/*/package.xml \
	revealnet_ros/interfaces/*/CMakeLists.txt revealnet_ros/interfaces/*/msg/*.msg)

$(STAMP): setup.py requirements/core.txt requirements/ros.txt requirements/dev.txt \
		requirements/ros_build.txt $(INTERFACE_FILES)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[core,ros,dev]'
	$(PY) -m pip install -q -r requirements/ros_build.txt
	$(PY) -m revealnet_ros.interfaces.build --prefix $(VENV)
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/revealnet demo --out demo_out

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(PY) -m pytest -q test

check: lint
	$(PY) -m pytest -q -m 'not ros and not slow' test

clean:
	rm -rf $(VENV) build install log demo_out
