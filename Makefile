# The two set-up commands of the README: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
RUNS := runs
# Tests run in parallel: each ROS test gets its own domain id and stays on loopback.
PYTEST_WORKERS ?= 2
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv test unit lint browser demo unseen bench reliability clean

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

# Learning-curve models per point, each from its own training seed: the goals judge their mean.
CURVE_SEEDS ?= 2
demo: $(STAMP)
	$(VENV)/bin/face-retarget demo --out $(RUNS)/demo --curve-seeds $(CURVE_SEEDS)
	@echo 'Live faces in a browser: start the graph (docs/NODES.md) with face_view, e.g.'
	@echo '  $(VENV)/bin/face_view --ros-args -r __ns:=/face -p model:=$(RUNS)/demo/model.pt'
	@echo 'then open http://127.0.0.1:8080/'

# The demo on faces nothing was tuned on (EVALUATION.md links them): a random Nikola face and
# a 20-actuator robot. Each is a full demo (UNSEEN_SAMPLES samples); run it before `make demo`
# so that EVALUATION.md links the fresh reports. Curves: CURVE_SEEDS training seeds, as make demo.
UNSEEN_SAMPLES ?= 20000
unseen: $(STAMP)
	$(VENV)/bin/face-retarget demo --robot evaluation/unseen/nikola_random_face.yaml --face-seed 7 \
	  --out $(RUNS)/unseen_nikola_random_face --samples $(UNSEEN_SAMPLES) \
	  --curve-seeds $(CURVE_SEEDS) --report evaluation/unseen/nikola_random_face.md --plots evaluation/unseen/plots_nikola_random_face --quiet
	$(VENV)/bin/face-retarget demo --robot evaluation/unseen/other20.yaml --face-seed 3 \
	  --out $(RUNS)/unseen_other20 --samples $(UNSEEN_SAMPLES) \
	  --curve-seeds $(CURVE_SEEDS) --report evaluation/unseen/other20.md --plots evaluation/unseen/plots_other20 --quiet

# Needs the model `make demo` trained; writes BENCHMARKS.md.
bench: $(STAMP)
	$(VENV)/bin/face-retarget bench --model $(RUNS)/demo/model.pt \
	  --human ../shared/data/human-arkit/alex_rom_3.csv ../shared/data/human-arkit/alex_rom_4.csv

# Fault injection into real processes; writes RELIABILITY.md. The soak streams a human take
# through the whole graph for SOAK_MINUTES (the report's 30; the whole target takes ~40 min).
SOAK_MINUTES ?= 30
reliability: $(STAMP)
	$(VENV)/bin/face-retarget reliability --minutes $(SOAK_MINUTES)

clean:
	rm -rf $(VENV) $(RUNS) build *.egg-info
