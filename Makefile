# Two commands on a fresh machine:
#   make demo   -- set up .venv (the core dependencies), build the models, run a G1 scenario
#                  end to end, write its recording
#   make test   -- same set-up plus the test, cluster and draw extras, then `make lint`
#                  (ruff, configured in pyproject.toml) and the test suite
# Every install is pinned by constraints.txt (all indirect dependencies); a changed
# pyproject.toml or constraints.txt reinstalls.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip install --quiet -c constraints.txt
STAMP := $(VENV)/.installed
EXTRAS_STAMP := $(VENV)/.installed-extras
MESH_STAMP := models/g1/generated/.built
DEMO ?= g1/apply_pressure
DEMO_DIR ?= out/demo

.PHONY: setup demo lint test test-slow benchmarks clean

$(STAMP): pyproject.toml constraints.txt
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(PIP) --upgrade pip
	$(PIP) torch==2.13.0
	$(PIP) -e .
	# The Fetch MJCF and meshes: the package's files only, not MuJoCo and the rest it depends
	# on (models/fetch/ASSETS.md says why they are not kept in this repository).
	$(PIP) --no-deps gymnasium-robotics==1.4.2
	touch $(STAMP)

# The extras for the test suite (tests that use Ray, pinocchio, MuJoCo and the diagram
# drawing run rather than skip). Rebuilt after every core install.
$(EXTRAS_STAMP): $(STAMP)
	$(PIP) -e '.[test,cluster,draw]'
	touch $(EXTRAS_STAMP)

$(MESH_STAMP): $(STAMP) models/g1/build_g1.py models/g1/g1_station.yaml
	$(PY) models/g1/build_g1.py

setup: $(STAMP) $(MESH_STAMP)

demo: setup
	$(PY) app.py run $(DEMO) --record $(DEMO_DIR)
	@echo "open $(DEMO_DIR)/recording.html in a browser"

lint: $(EXTRAS_STAMP)
	$(PY) -m ruff check .

test: setup $(EXTRAS_STAMP) lint
	$(PY) -m pytest -q

test-slow: setup $(EXTRAS_STAMP)
	$(PY) -m pytest -q -m slow --timeout 1800

clean:
	rm -rf out .pytest_cache
