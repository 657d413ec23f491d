# DeepSpatial — the two commands a user needs: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SHARED ?= $(abspath ../shared)

# The model and the development data are never committed: tests find them through the environment.
ifneq ($(wildcard $(SHARED)/models/yolox_nano/yolox_nano.onnx),)
export DEEPSPATIAL_MODEL ?= $(SHARED)/models/yolox_nano/yolox_nano.onnx
endif
ifneq ($(wildcard $(SHARED)/data/ucy),)
export DEEPSPATIAL_UCY_DIR ?= $(SHARED)/data/ucy
endif
export ROS_LOG_DIR ?= $(CURDIR)/.ros_log
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export FASTRTPS_DEFAULT_PROFILES_FILE ?= $(CURDIR)/config/fastdds.xml
export PIP_DISABLE_PIP_VERSION_CHECK := 1

DURATION ?= 60
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
QUIET := { grep -v 'is ignored' || true; }

.PHONY: venv browser postgres test demo bench perf eval soak clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip 2>&1 | $(QUIET)
	$(PY) -m pip install -q -e ".[ros,test,cpu,sim,fleet]" 2>&1 | $(QUIET)
	$(PY) -c "import numpy, scipy, filterpy, onnxruntime, transitions, fastapi, rclpy"
	touch $(STAMP)

# Debian's chromium for the dashboard's browser test (Playwright drives it; no browser download).
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
browser:
	test -x /usr/bin/chromium || { $(SUDO) apt-get update -q && $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; }

# Debian's PostgreSQL server binaries for the fleet tests (each test starts its own cluster in a temp dir).
postgres:
	ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || { $(SUDO) apt-get update -q && $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q postgresql; }

test: $(STAMP) browser postgres
	$(PY) -m pytest -q -p no:cacheprovider -rf --durations=25

# Without ../shared (a user's own machine) the model is downloaded once, sha256-checked, into the user cache.
demo: $(STAMP)
	$(VENV)/bin/deepspatial model path >/dev/null 2>&1 || $(VENV)/bin/deepspatial model fetch
	$(VENV)/bin/deepspatial demo --duration $(DURATION)

eval: $(STAMP)
	$(PY) -m benchmarks.eval_loso
	$(PY) -m benchmarks.eval_ucy

bench: $(STAMP)
	$(VENV)/bin/deepspatial bench --seeds 5 --out artifacts/bench

perf: $(STAMP)
	$(PY) -m benchmarks.perception_cost
	$(PY) -m benchmarks.lexical_cost
	$(PY) -m benchmarks.decision_cost
	$(PY) -m benchmarks.detector_latency

soak: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider -m soak

clean:
	rm -rf $(VENV) .ros_log build *.egg-info
