# One-command setup for people without ROS (Debian, Python 3.11).
#   make demo  - create .venv, install everything, run the main job (rumpl demo)
#   make test  - same install (idempotent, fast when done), then the test suite
#   make test-mhp - the optional MHP extra in its own .venv-mhp (numpy<2 for
#                mediapipe), then test/mhp there (about 5 min from scratch)
# The install runs once and leaves a stamp file; it runs again only when a file
# that decides what gets installed changes (or after `make clean`).
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check
# (the C kernels too: the editable install compiles them, so an edited .c file means a rebuild)
INSTALL_INPUTS := requirements.txt requirements-dev.txt setup.py setup.cfg package.xml pyproject.toml \
	$(wildcard rumpl_ros/native/*.c)

MHP_VENV := .venv-mhp
MHP_STAMP := $(MHP_VENV)/.installed
MHP_PY := $(MHP_VENV)/bin/python
MHP_PIP := $(MHP_PY) -m pip --disable-pip-version-check

.PHONY: demo test install lint clean venv-mhp test-mhp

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

# The MHP extra (anny + mediapipe 0.10.21) cannot share .venv: mediapipe needs
# numpy<2 and protobuf<5. Same stamp logic as the main install.
$(MHP_STAMP): requirements-mhp.txt setup.py setup.cfg package.xml pyproject.toml
	test -x $(MHP_PY) || $(PYTHON) -m venv $(MHP_VENV)
	$(MHP_PIP) install --quiet --upgrade pip
	$(MHP_PIP) install --quiet -r requirements-mhp.txt
	$(MHP_PIP) install --quiet --no-deps --no-build-isolation -e .
	touch $(MHP_STAMP)

venv-mhp: $(MHP_STAMP)

# test/mhp inside .venv-mhp (the first anny model build adds about 2 min, cached in ~/.cache/anny).
test-mhp: $(MHP_STAMP)
	$(MHP_PY) -m pytest -q -p no:cacheprovider test/mhp

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) $(MHP_VENV) build install log *.egg-info
