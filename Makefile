# The two commands of the README: `make demo` (the main job) and `make test` (lint, format check
# and the whole suite; .ci/run calls it). `make check`: lint, format check and the fast tests
# (no `ros` and no `slow` marker, see pytest.ini), under a minute on a 2-core CPU.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test check lint setup clean

setup: $(STAMP)

$(STAMP): setup.py requirements/core.txt requirements/ros.txt requirements/dev.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[core,ros,dev]'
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
