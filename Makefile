# particle_sim — the two commands a new machine needs: `make run` and `make test`.
# Both create .venv/ with the pinned dependencies on first use and compile the tracer into
# numba's cache (.venv/var/cache/particle_sim); `make setup` does only that.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.particle_sim-installed
WARM := $(VENV)/.particle_sim-compiled
# The kernels are made of these (particle_sim/kernel_cache.py): a change compiles them again.
KERNEL_SOURCES := $(wildcard particle_sim/*.py particle_sim/flows/*.py particle_sim/physics/*.py \
	particle_sim/engine/*.py)
# Every process that joins a ROS graph stays on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export PYTHONUNBUFFERED := 1

.PHONY: setup test run bench clean

setup: $(WARM)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

$(WARM): $(STAMP) $(KERNEL_SOURCES)
	$(VENV)/bin/particle-sim warm-up
	touch $(WARM)

test: setup
	$(PY) -m pytest

run: setup
	$(PY) -m particle_sim.cli.main demo

# The benchmarks run in their own venv: the peers they time (JAX, diffrax) are pinned in
# requirements-bench.txt and never enter the runtime environment.
BENCH_VENV := .venv-bench
BENCH_PY := $(BENCH_VENV)/bin/python

bench:
	test -x $(BENCH_PY) || $(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_PY) -m pip install --disable-pip-version-check -q -r requirements.txt -r requirements-bench.txt
	$(BENCH_PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	$(BENCH_PY) bench/tracer.py --n 100000 --forces both --json
	$(BENCH_PY) bench/tolerance.py --forces drag
	$(BENCH_PY) bench/tolerance.py --forces all
	$(BENCH_PY) bench/ensemble.py --json

clean:
	rm -rf build install log runs $(VENV)/var/cache/particle_sim $(WARM)
