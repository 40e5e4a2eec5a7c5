# The two set-up commands of the README: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
RUNS := runs
# Tests run in parallel: each ROS test gets its own domain id and stays on loopback.
PYTEST_WORKERS ?= 2
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv test lint demo clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check face_retarget test launch setup.py

test: $(STAMP) lint
	$(VENV)/bin/pytest -q -n $(PYTEST_WORKERS) test

demo: $(STAMP)
	$(VENV)/bin/face-retarget demo --out $(RUNS)/demo

clean:
	rm -rf $(VENV) $(RUNS) build *.egg-info
