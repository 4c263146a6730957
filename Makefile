# hubbeam_ros: the commands a newcomer needs. See README.md.
#
#   make test            the test suite in .venv (created or updated first)
#   make demo            one simulated run, bag + JSON summary under bags/demo
#   make bench           every bench/*.py script, in order (not part of CI)
#   make test-bench-env  the test suite against the bench's library versions
#   make colcon          colcon build of the ament_python package into build/ install/ log/
#   make venv            only create/update .venv
#   make clean           remove build products (keeps the venvs); distclean removes those too

SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

# Interpreter for the venvs: the first of python3.12 on PATH, the newest
# ~/.pyenv/versions/3.12*, python3 -- each only if it actually runs (a pyenv
# shim for a version that is not selected is on PATH but fails).
define first_python
for c in python3.12 $$(ls -d $(HOME)/.pyenv/versions/3.12*/bin/python 2>/dev/null | sort -rV) python3; do \
  if command -v "$$c" >/dev/null 2>&1 && "$$c" -c 'import sys' >/dev/null 2>&1; then command -v "$$c"; exit 0; fi; \
done; echo python3
endef
ifeq ($(origin PYTHON),undefined)
PYTHON := $(shell $(first_python))
endif
# The bench-library venv must be Python 3.12, as on Ubuntu 24.04.
BENCH_PYTHON ?= $(PYTHON)

VENV ?= .venv
BENCH_VENV ?= .venv-bench
PY := $(VENV)/bin/python

PKG_FILES := setup.py setup.cfg
REQS := requirements.txt requirements-test.txt
BENCH_REQS := requirements-bench-env.txt requirements.txt requirements-test.txt

PYTEST_ARGS ?= -q test
DEMO_OUT ?= bags/demo
DEMO_ARGS ?= --initial-angle 0.3 --out $(DEMO_OUT) --json $(DEMO_OUT)/summary.json --plot $(DEMO_OUT)/spot.png

COLCON ?= $(PY) -m colcon
COLCON_ARGS ?=

.PHONY: help venv test demo bench test-bench-env colcon clean distclean

help:
	@sed -n '3,10s/^#//p' Makefile

# ---- virtual environments ------------------------------------------------
# A venv is made once; its .installed stamp is redone when the requirements
# or the packaging files change, so an existing venv is reused otherwise.
$(VENV)/bin/python:
	@echo "make: creating $(VENV) with $(PYTHON) ($$($(PYTHON) -V 2>&1))"
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: $(REQS) $(PKG_FILES) | $(VENV)/bin/python
	@echo "make: installing requirements and hubbeam_ros (editable) into $(VENV) ($$($(PY) -V 2>&1))"
	$(PY) -m pip install -q -r requirements.txt -r requirements-test.txt -e .
	@touch $@

venv: $(VENV)/.installed
	@echo "make: $(VENV) ready: $$($(PY) -V 2>&1) at $$(readlink -f $(PY))"

$(BENCH_VENV)/bin/python:
	@v=$$($(BENCH_PYTHON) -c 'import sys; print("%d.%d" % sys.version_info[:2])'); \
	if [ "$$v" != 3.12 ]; then \
	  echo "make: $(BENCH_VENV) needs Python 3.12 (Ubuntu 24.04); $(BENCH_PYTHON) is $$v. Set BENCH_PYTHON=/path/to/python3.12." >&2; exit 1; fi
	@echo "make: creating $(BENCH_VENV) with $(BENCH_PYTHON) ($$($(BENCH_PYTHON) -V 2>&1))"
	$(BENCH_PYTHON) -m venv $(BENCH_VENV)

$(BENCH_VENV)/.installed: $(BENCH_REQS) $(PKG_FILES) | $(BENCH_VENV)/bin/python
	@echo "make: installing the bench's library versions into $(BENCH_VENV)"
	$(BENCH_VENV)/bin/python -m pip install -q -r requirements-bench-env.txt -r requirements.txt -r requirements-test.txt -e .
	@touch $@

# ---- the everyday targets ------------------------------------------------
test: $(VENV)/.installed
	$(PY) -m pytest $(PYTEST_ARGS)

demo: $(VENV)/.installed
	@test -n "$(DEMO_OUT)"
	rm -rf -- "$(DEMO_OUT)"
	$(VENV)/bin/hubbeam sim $(DEMO_ARGS)

bench: $(VENV)/.installed
	@shopt -s nullglob; scripts=(bench/*.py); \
	if [ $${#scripts[@]} -eq 0 ]; then echo "make bench: no bench/*.py scripts yet"; exit 0; fi; \
	for s in "$${scripts[@]}"; do \
	  echo "=== $$s"; $(PY) "$$s"; echo; \
	done

test-bench-env: $(BENCH_VENV)/.installed
	@$(BENCH_VENV)/bin/python -c 'import sys, importlib.metadata as m; \
	print("make: bench libraries: Python", sys.version.split()[0], *(f"{p} {m.version(p)}" for p in ("numpy", "scipy", "matplotlib", "PyYAML", "control", "rosbags", "mcap")))'
	$(BENCH_VENV)/bin/python -m pytest $(PYTEST_ARGS)

# colcon build of the ament_python package, as on the bench but without ROS
# (the bench's commands are in README.md). Only hubbeam_ros is built: the
# crawl from . stops at the package found there, so msg_defs/ (hubbeam_msgs,
# ament_cmake + rosidl, which needs a sourced ROS) is not discovered. colcon
# does not check that an exec_depend outside the workspace is installed, so
# this build succeeds; `ros2 run` would need hubbeam_msgs built beside it.
colcon: $(VENV)/.installed
	@echo "make colcon: building hubbeam_ros only; hubbeam_msgs (msg_defs/) needs ROS and is built on the bench"
	$(COLCON) build --base-paths . --packages-select hubbeam_ros $(COLCON_ARGS)

clean:
	rm -rf build install log .pytest_cache *.egg-info
	find . -path ./.venv -prune -o -path ./$(BENCH_VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) $(BENCH_VENV)
