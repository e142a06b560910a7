# Two commands on a fresh machine:
#   make demo   -- set up .venv, build the models, run a G1 scenario end to end, write its recording
#   make test   -- same set-up, then the test suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
MESH_STAMP := models/g1/generated/.built
DEMO ?= g1/apply_pressure
DEMO_DIR ?= out/demo

.PHONY: setup demo test test-slow benchmarks clean

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e .
	touch $(STAMP)

$(MESH_STAMP): $(STAMP) models/g1/build_g1.py models/g1/g1_station.yaml
	$(PY) models/g1/build_g1.py

setup: $(STAMP) $(MESH_STAMP)

demo: setup
	$(PY) app.py run $(DEMO) --record $(DEMO_DIR)
	@echo "open $(DEMO_DIR)/recording.html in a browser"

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

clean:
	rm -rf out .pytest_cache
