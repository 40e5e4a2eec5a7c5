# The two set-up commands of the README: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
RUNS := runs
# Tests run in parallel: each ROS test gets its own domain id and stays on loopback.
PYTEST_WORKERS ?= 2
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv test unit lint browser demo bench reliability clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	touch $(STAMP)

# ruff (ruff.toml), types (setup.cfg [mypy]) and the layer contracts (setup.cfg [importlinter]).
lint: $(STAMP)
	$(VENV)/bin/ruff check face_retarget test launch setup.py
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

# The page tests (test/nodes/test_face_view.py) load face_view in a real headless Chromium:
# Debian's package, installed here when missing (the tests run as root).
browser:
	command -v chromium >/dev/null || (apt-get update && apt-get install -y --no-install-recommends chromium)

test: $(STAMP) lint browser
	$(VENV)/bin/pytest -q -n $(PYTEST_WORKERS) test

# The unit tests only: no node processes, no subprocesses, no shared data (markers in setup.cfg).
unit: $(STAMP)
	$(VENV)/bin/pytest -q -n $(PYTEST_WORKERS) -m 'not graph and not process and not data' test

demo: $(STAMP)
	$(VENV)/bin/face-retarget demo --out $(RUNS)/demo
	@echo 'Live faces in a browser: start the graph (docs/NODES.md) with face_view, e.g.'
	@echo '  $(VENV)/bin/face_view --ros-args -r __ns:=/face -p model:=$(RUNS)/demo/model.pt'
	@echo 'then open http://127.0.0.1:8080/'

# Needs the model `make demo` trained; writes BENCHMARKS.md.
bench: $(STAMP)
	$(VENV)/bin/face-retarget bench --model $(RUNS)/demo/model.pt \
	  --human ../shared/data/human-arkit/alex_rom_3.csv ../shared/data/human-arkit/alex_rom_4.csv

# Fault injection into real processes; writes RELIABILITY.md.
reliability: $(STAMP)
	$(VENV)/bin/face-retarget reliability

clean:
	rm -rf $(VENV) $(RUNS) build *.egg-info
