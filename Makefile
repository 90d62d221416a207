# ellipsoid_nav developer entry points. Each target builds .venv first if it is missing or stale.
#   make demo [MAP=map-5] [BASE=unicycle] [SENSING=map|lidar] [LASER_OFFSET=0.1]
#                           closed-loop demo over Fast DDS: 4 processes, a bag under bags/, a PNG
#                           (BASE=unicycle: a differential-drive base on /cmd_vel, by default with
#                           lidar sensing from a laser frame 0.1 m ahead of base_link;
#                           SENSING= / LASER_OFFSET= override, LASER_OFFSET=0: no laser frame)
#   make test               the whole pytest suite (what CI runs)
#   make test-blas          the suite under other OpenBLAS kernels / thread counts (.ci/blas-matrix)
#   make paper [QUICK=1]    the paper's Table II, motion-error and compute-time figures -> docs/results.md
#                           (QUICK=1: a few minutes, -> build/paper-quick/results.md)
#   make bench              perception and MPC speed, reference vs default
#   make bags               regenerate the committed replay bags in bags/
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
MAP ?= map-5
BASE ?= holonomic
SENSING ?=
LASER_OFFSET ?=
PLANNER ?=
PERCEPTION ?=
PYTEST_ARGS ?=

SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
# pip's machine-wide config names index folders that may not exist; hide only those lines.
PIP_FILTER := 2>&1 | sed '/is ignored: it is neither a file nor a directory/d'

# DDS never leaves this machine (DESIGN §2).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: venv demo test test-blas paper bench bags clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-test.txt constraints.txt setup.py package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check \
		-c constraints.txt -r requirements.txt -r requirements-test.txt $(PIP_FILTER)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps -e . $(PIP_FILTER)
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/ellipsoid-nav demo --map $(MAP) --base $(BASE) \
		$(if $(SENSING),--sensing $(SENSING),) $(if $(LASER_OFFSET),--laser-offset $(LASER_OFFSET),) \
		$(if $(PLANNER),--planner-config $(PLANNER),) $(if $(PERCEPTION),--perception-config $(PERCEPTION),)

test: $(STAMP)
	$(PY) -m pytest -q $(PYTEST_ARGS)

test-blas: $(STAMP)
	bash .ci/blas-matrix

paper: $(STAMP)
	$(VENV)/bin/ellipsoid-nav bench paper $(if $(QUICK),--quick,)

bench: $(STAMP)
	$(VENV)/bin/ellipsoid-nav bench speed

bags: $(STAMP)
	$(VENV)/bin/ellipsoid-nav bags regenerate

clean:
	rm -rf $(VENV) build install log .pytest_cache
