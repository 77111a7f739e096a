# skobj_ros on a plain machine: everything lives in .venv at the repo root.
# `make install` is idempotent (re-runs only when the requirements or setup.py change).
PYTHON3 ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.skobj_ros-installed
# DDS stays on this machine; logs go to a temp dir (see README "Development").
# The tests run on two pytest-xdist workers, each in a domain of its own (test/conftest.py).
ROS_ENV := ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( $$$$ % 90 + 5 ))} \
	ROS_LOG_DIR=$${ROS_LOG_DIR:-$$(mktemp -d)}

.PHONY: install test demo lint clean

install: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt setup.py package.xml skobj_ros/backends/_stem.c
	test -x $(PY) || $(PYTHON3) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements-dev.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $(STAMP)

test: install
	$(ROS_ENV) timeout -k 20 1440 $(PY) -m pytest -q -n 2 --dist worksteal test

lint: install
	$(PY) -m pytest -q test/test_flake8.py test/test_pep257.py test/test_mypy.py

demo: install
	$(ROS_ENV) $(PY) -m skobj_ros demo

clean:
	rm -rf $(VENV) build install log *.egg-info skobj_ros/*.so skobj_ros/*/*.so .mypy_cache
