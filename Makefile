# hubbeam_ros: the commands a newcomer needs. See README.md.
#
#   make test            the test suite in .venv (created or updated first); with a ROS 2
#                        core present (../shared/ros2-jazzy or /opt/ros/jazzy) also the
#                        real-rclpy tests, against the workspace .ros-ws (built first)
#   make ros-ws          colcon build of hubbeam_msgs + hubbeam_ros into .ros-ws (when sources changed)
#   make ros-env         unpack the ROS core (.ros2-jazzy) and install its venv needs
#   make demo            one simulated run, bag + JSON summary under bags/demo
#   make bench           every bench/*.py script, in order (not part of CI)
#   make test-bench-env  the test suite against the bench's library versions
#   make colcon          colcon build of the ament_python package into build/ install/ log/
#   make venv            only create/update .venv
#   make clean           remove build products (keeps the venvs); distclean removes those too
#   make ros-shell       print how to get the test environment in a shell
#   make ros-demo        the sim graph on real rclpy + DDS for 40 s; summary in bags/ros-demo
#                        (DURATION= INITIAL_ANGLE= SEED= PLANT= LAYOUT=rig|nodes|lockstep GRAPH=sim|bench PHYSICS=process|inline)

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

.PHONY: help venv test demo bench test-bench-env colcon clean distclean ros-env ros-ws ros-shell ros-demo

help:
	@sed -n '3,18s/^#//p' Makefile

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


# ---- ROS 2 for the real-rclpy tests --------------------------------------
# A ROS 2 Jazzy core is taken from ../shared/ros2-jazzy (unpacked into
# .ros2-jazzy; here and in CI) or else /opt/ros/jazzy (the bench). ROS=off
# runs the suite without it (the real-rclpy tests then skip with the reason).
ROS ?= auto
ROS_SHARED ?= ../shared/ros2-jazzy
ROS_OPT ?= /opt/ros/jazzy
ROS_CORE ?= .ros2-jazzy
ROS_WS ?= .ros-ws
ifeq ($(ROS),off)
ROS_KIND := none
else ifneq ($(wildcard $(ROS_SHARED)/install.sh),)
ROS_KIND := shared
ROS_SETUP := $(ROS_CORE)/activate.sh
else ifneq ($(wildcard $(ROS_OPT)/setup.bash),)
ROS_KIND := opt
ROS_SETUP := $(ROS_OPT)/setup.bash
else
ROS_KIND := none
endif

# The sources whose change needs a new colcon build: the interface package,
# the packaging files, the list of nodes (one executable each) and the data
# directories (a new file there is a new symlink). --symlink-install keeps
# edits of Python files, configs and launch files live without a build.
ROS_WS_SRCS := $(shell find msg_defs -type f 2>/dev/null) setup.py setup.cfg package.xml \
  resource/hubbeam_ros hubbeam_ros/nodes/graph.py $(wildcard config launch urdf)

# Shell prefix: the core, then the workspace; DDS on this machine only; the
# venv first on PATH (the ros2 command line runs on `python3` from PATH).
ROS_ENV = set +u; . $(ROS_SETUP); . $(ROS_WS)/install/setup.bash; set -u; \
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST PATH="$(abspath $(VENV))/bin:$$PATH";

ifeq ($(ROS_KIND),none)
TEST_PREREQS :=
TEST_ENV := export HUBBEAM_ROS_TESTS_REASON="no ROS 2 core: neither $(ROS_SHARED) nor $(ROS_OPT) exists (or ROS=off)";
else
TEST_PREREQS := $(ROS_WS)/.built
TEST_ENV := $(ROS_ENV)
endif

$(VENV)/.ros-installed: requirements-ros-dev.txt $(VENV)/.installed
	@echo "make: installing the ROS side's Python needs into $(VENV) (requirements-ros-dev.txt)"
	$(PY) -m pip install -q -r requirements-ros-dev.txt
	@touch $@

ifeq ($(ROS_KIND),shared)
# install.sh unpacks again only when the archive changed (it keeps a checksum)
$(ROS_SETUP): $(ROS_SHARED)/ros2-jazzy-core-py312.tar.zst $(ROS_SHARED)/install.sh
	sh $(ROS_SHARED)/install.sh $(ROS_CORE)
	@touch $@
endif

ros-env: $(VENV)/.ros-installed $(ROS_SETUP)
ifeq ($(ROS_KIND),none)
	@echo "make ros-env: no ROS 2 core here (neither $(ROS_SHARED) nor $(ROS_OPT))" >&2; exit 1
else
	@echo "make: ROS 2 ($(ROS_KIND)) from $(ROS_SETUP); venv $(VENV)"
endif

$(ROS_WS)/.built: $(ROS_WS_SRCS) $(VENV)/.ros-installed $(ROS_SETUP)
	@echo "make: colcon build of hubbeam_msgs and hubbeam_ros into $(ROS_WS) (symlink install)"
	set +u; . $(ROS_SETUP); set -u; \
	$(PY) -m colcon --log-base $(ROS_WS)/log build --build-base $(ROS_WS)/build --install-base $(ROS_WS)/install \
	  --base-paths . msg_defs --symlink-install --event-handlers console_cohesion- status- $(ROS_WS_COLCON_ARGS) \
	  --cmake-args -DPython3_EXECUTABLE=$(abspath $(PY)) -DBUILD_TESTING=OFF
	@touch $@

ros-ws: $(ROS_WS)/.built

ros-shell: $(TEST_PREREQS)
ifeq ($(ROS_KIND),none)
	@echo "no ROS 2 core here: the real-rclpy tests skip"
else
	@echo 'set +u; . $(ROS_SETUP); . $(ROS_WS)/install/setup.bash; export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=<yours>'
endif

# ---- the everyday targets ------------------------------------------------
test: $(VENV)/.installed $(TEST_PREREQS)
	@start=$$(date +%s); rc=0; ( $(TEST_ENV) $(PY) -m pytest $(PYTEST_ARGS) ) || rc=$$?; \
	echo "make test: pytest took $$(( $$(date +%s) - start )) s (ROS 2: $(ROS_KIND))"; exit $$rc

# the sim graph on real rclpy + Cyclone DDS, wall-clock real time (see README "On real ROS 2")
ROS_DEMO_OUT ?= bags/ros-demo
DURATION ?= 40
INITIAL_ANGLE ?= 0.3
SEED ?= 0
PLANT ?= hubbeam_ros.rig.standin:make_standin
LAYOUT ?= rig
PHYSICS ?= process
GRAPH ?= sim
ros-demo: $(VENV)/.installed $(TEST_PREREQS)
ifeq ($(ROS_KIND),none)
	@echo "make ros-demo: no ROS 2 core here (neither $(ROS_SHARED) nor $(ROS_OPT)); see README" >&2; exit 1
else
	rm -rf -- "$(ROS_DEMO_OUT)"
	$(ROS_ENV) export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( $$$$ % 90 + 5 ))}; \
	  $(PY) -m hubbeam_ros.runtime.ros_demo --graph $(GRAPH) --layout $(LAYOUT) --physics $(PHYSICS) --duration $(DURATION) \
	  --initial-angle $(INITIAL_ANGLE) --seed $(SEED) --plant $(PLANT) --out $(ROS_DEMO_OUT)
endif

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
	HUBBEAM_ROS_TESTS_REASON="make test-bench-env runs without ROS: the workspace's executables run on $(VENV) (make test runs the real-rclpy tests)" \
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
	rm -rf build install log .pytest_cache *.egg-info $(ROS_WS)
	find . -path ./.venv -prune -o -path ./$(BENCH_VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) $(BENCH_VENV) $(ROS_CORE)
