# driveobs: two commands do everything on a fresh machine (see README.md).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo demo-closed-loop test lint bench docs browser clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/driveobs paper --out results/paper
	$(VENV)/bin/driveobs reproduce all --out results
	$(VENV)/bin/driveobs report results --out results/report.html

# the sensorless closed loops (issue 12): the three scenarios (also part of `reproduce all` above) and the
# IM's closed-loop map, where each observer loses control over the (speed, load) plane
CLOSED_LOOP := im-sensorless-regeneration pmsm-sensorless-standstill wrsm-sensorless-start

demo-closed-loop: $(STAMP)
	for s in $(CLOSED_LOOP); do $(VENV)/bin/driveobs reproduce $$s --out results/closed-loop/$$s || exit 1; done
	$(VENV)/bin/driveobs map im --kind closed-loop --out results/closed-loop/im-map
	$(VENV)/bin/driveobs report results/closed-loop --out results/closed-loop/report.html

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/mypy src

# the HTML report's browser tests use Debian's chromium (installed here when missing; no browser download)
CHROMIUM := /usr/bin/chromium
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)

browser:
	@test -x $(CHROMIUM) || { $(SUDO) apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq chromium >/dev/null; }

# the tests run on every core (pytest-xdist), one test file per worker at a time (module fixtures stay whole)
TEST_WORKERS ?= auto

test: lint browser docs
	$(VENV)/bin/pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(PY) benchmarks/run.py

DOCS_STAMP := $(VENV)/.installed-docs

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e ".[docs]"
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(VENV)/bin/sphinx-build -W --keep-going -q -b html docs/sphinx build/docs
	@echo "documentation -> build/docs/index.html"

clean:
	rm -rf $(VENV) results build src/*.egg-info
