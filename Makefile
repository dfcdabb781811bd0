# wbik — two commands on a fresh machine: `make demo` and `make test`.
# Both bootstrap .venv from requirements.lock (exact pins) on first use.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# ROS 2 (`wbik ros2` and tests/ros2/) in an environment of its own: the ROS 2 wheels re-execute every Python
# installed beside them with their LD_LIBRARY_PATH, which the rest of wbik never needs.
ROS_VENV  := .venv-ros2
ROS_PY    := $(ROS_VENV)/bin/python
ROS_STAMP := $(ROS_VENV)/.installed
PROTOS := $(wildcard schemas/wbik/v1/*.proto)

.PHONY: demo test lint bench proto clean-venv serve images ros2

$(STAMP): requirements.lock pyproject.toml $(wildcard service/wbik/core/kernel/*.[ch])
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "wbik needs Python 3.11, found " + sys.version' 
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

$(ROS_STAMP): requirements-ros2.lock pyproject.toml $(STAMP)
	$(PYTHON) -m venv $(ROS_VENV)
	$(ROS_PY) -m pip install --quiet -r requirements-ros2.lock
	$(ROS_PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(ROS_STAMP)

demo: $(STAMP)
	$(VENV)/bin/wbik demo

# The TypeScript MCAP cross-check (tests/test_log_ts.py) reads logs with @mcap/core under Node.
TS_DEPS := tests/ts/node_modules/.package-lock.json
$(TS_DEPS): tests/ts/package.json tests/ts/package-lock.json
	cd tests/ts && npm ci --no-audit --no-fund

# Lint and type checks first (seconds), then the suite, then the IK core's tests again without the
# compiled kernel (its numpy path, run as the core: tests/conftest.py marks them), then the ROS 2 part
# against a real ROS 2 (tests/ros2/, run in .venv-ros2 beside the processes of .venv); any failing fails it.
test: lint $(TS_DEPS) $(ROS_STAMP)
	$(PY) -m pytest -q
	WBIK_KERNEL=0 $(PY) -m pytest -q -m core
	$(ROS_PY) -m pytest -q --confcutdir=tests/ros2 tests/ros2

# ruff on service/, clients/ and tests/; mypy, strict, on the IK core (service/wbik/core/). Config: pyproject.toml.
lint: $(STAMP)
	@status=0; \
	$(PY) -m ruff check --output-format concise service clients tests || { status=1; \
	  echo "make lint: ruff found the problems above ('$(VENV)/bin/ruff check --fix' repairs those marked [*])"; }; \
	$(PY) -m mypy || { status=1; echo "make lint: mypy found the type errors above in service/wbik/core"; }; \
	exit $$status

# Every speed claim, measured next to its anchor: BENCH_ARGS="--quick" or "--only roundtrip".
bench: $(STAMP) $(ROS_STAMP)
	$(PY) tests/bench/run.py $(BENCH_ARGS)

serve: $(STAMP)
	$(VENV)/bin/wbik serve

# The README's pictures in docs/images/: the Go1 trotting, rendered by MuJoCo offscreen (EGL, e.g. Debian's
# libegl-mesa0), and `wbik plot` of a closed-loop walk (serve, sim and walk as processes on a free loopback port).
images: $(STAMP)
	MUJOCO_GL=egl $(PY) docs/images/render.py

# The ROS 2 node for a running `wbik serve` (README, ROS 2): ROS2_ARGS="--robot g1 --ros-args -r __ns:=/g1".
ros2: $(ROS_STAMP)
	$(ROS_VENV)/bin/wbik ros2 $(ROS2_ARGS)

# Regenerate the Python message code from schemas/ (a test fails when it is stale).
proto: $(STAMP)
	$(PY) -m wbik.codegen

clean-venv:
	rm -rf $(VENV) $(ROS_VENV)
