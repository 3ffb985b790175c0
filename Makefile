# One-command setup for people without ROS (Debian, Python 3.11).
#   make demo  - create .venv, install everything, run the main job (rumpl demo)
#   make test  - same install (idempotent, fast when done), then the test suite
# The install runs once and leaves a stamp file; it runs again only when a file
# that decides what gets installed changes (or after `make clean`).
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check
INSTALL_INPUTS := requirements.txt requirements-dev.txt setup.py setup.cfg package.xml pyproject.toml

.PHONY: demo test install lint clean

# Order matters: a new venv has pip 23 and setuptools 65, which cannot build an
# editable wheel without the `wheel` package under --no-build-isolation;
# requirements-dev.txt brings the pinned setuptools 79 (bdist_wheel built in) first.
$(STAMP): $(INSTALL_INPUTS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet -r requirements-dev.txt
	$(PIP) install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rumpl demo

test: $(STAMP)
	$(PY) -m pytest -q test

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build install log *.egg-info
