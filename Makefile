# One entry point for set-up, tests, benchmarks and the demo.
# Every target bootstraps what it needs: a virtual environment in .venv with the
# pinned dependencies of requirements.txt, the project installed editable, and
# the LCM bindings generated into build/lcmgen.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.setup-stamp
LCMS   := $(wildcard lcmtypes/*.lcm)
GEN    := build/lcmgen/mrobot/__init__.py
PYTEST_ARGS ?=

.PHONY: setup sysdeps lcmgen test test-fast bench demo demo-rmmt replay-refs clean help

help:
	@echo "make setup   - create .venv, install pinned deps, generate LCM bindings"
	@echo "make sysdeps - Debian packages some tests need (nftables, chromium; as root, CI runs it)"
	@echo "make test    - run the whole test suite (inside an isolated network namespace)"
	@echo "make test-fast - the tests that start no other process (the edit loop)"
	@echo "make bench   - run every benchmark and print figures against baselines"
	@echo "make demo    - run the simulated team end to end and record an LCM log; prints the console's URL"
	@echo "make demo-rmmt - autonomous thermal scan of the 2000 sq ft room through the real daemons: dataset, maps, report; prints the console's URL"
	@echo "               (CONSOLE_PORT=8080; DEMO_ARGS=--no-console: no console)"
	@echo "make replay-refs - re-record the process-replay logs in tests/data/replay"
	@echo "               (REPLAY_ARGS=--references: only the reference outputs)"
	@echo "make clean   - remove build output (keeps .venv)"

$(STAMP): requirements.txt pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps -e .
	@touch $(STAMP)

$(GEN): $(LCMS) $(STAMP)
	$(PY) -c "import lcmtypes; lcmtypes.generate()"
	@# the native kernels of the localiser and the planner (optional: numpy takes over if they fail)
	-$(PY) -m host.localizer.gn_native --build
	-$(PY) -m host.planner.native --build

lcmgen: $(GEN)

setup: $(STAMP) $(GEN)

# Debian packages the tests use beyond Python (as root; CI runs this target):
# - nftables (`nft`): the 20 % datagram-loss test inside the test namespace (this kernel
#   has no netem qdisc); without it that test says why and is skipped, except under CI;
# - chromium (+ a font): the browser tests of the web console, driven by Playwright from
#   the tests (never `playwright install`);
# - openssl: the console's HTTPS test makes its certificate with it.
SYSDEPS := nftables chromium fonts-dejavu-core openssl
sysdeps:
	@if command -v nft >/dev/null 2>&1 && command -v chromium >/dev/null 2>&1 && command -v openssl >/dev/null 2>&1; then \
	  echo "sysdeps: nftables and $$(chromium --version 2>/dev/null) present"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(SYSDEPS); \
	else echo "sysdeps: as root, run: apt-get install $(SYSDEPS)"; exit 1; fi

# Tests run side by side on every core (pytest-xdist; each worker has a udpm port of its
# own inside the namespace), whole modules at a time, the longest first (LONG_MODULES in
# tests/conftest.py), and print the 20 slowest and the 20 most CPU-costly. The heavy
# multi-process tests follow the simulated clock (sim.clock), so they run beside the
# others. One worker more than the cores: a multi-process test spends part of its time
# waiting on its processes and the simulated clock, and the third worker fills those gaps
# (2 cores, nothing beside it: 6 min 34 s with 3 workers against 7 min 55 s with 2).
# TEST_JOBS=1: all one at a time; TEST_JOBS=auto: one worker a core.
TEST_JOBS ?= $(shell echo $$(( $$(nproc 2>/dev/null || echo 1) + 1 )))
XDIST = $(if $(filter 1,$(1)),-p no:xdist,-n $(1) --dist loadfile --no-loadscope-reorder)

test: setup
	$(PY) -m sim.isolate -- $(PY) -m pytest $(call XDIST,$(TEST_JOBS)) --durations=20 --cpu-top=20 $(PYTEST_ARGS)

# The edit loop: every test that starts no other process (no daemons, simulators or
# browser) and runs no minutes of simulated scan or deployment (tests/conftest.py).
FAST_JOBS ?= auto
test-fast: setup
	$(PY) -m sim.isolate -- $(PY) -m pytest $(call XDIST,$(FAST_JOBS)) -m "not multiprocess and not slow" --durations=20 $(PYTEST_ARGS)

bench: setup
	$(PY) -m sim.isolate -- $(PY) -m bench $(BENCH_ARGS)

# the console of a demo listens inside the isolated network; sim.forward makes it
# reachable at http://127.0.0.1:$(CONSOLE_PORT) of this machine (DEMO_ARGS=--no-console: none)
CONSOLE_PORT ?= 8080

demo: setup
	$(PY) -m sim.forward $(CONSOLE_PORT) -- $(PY) -m mrobot_launch.demo --console-port $(CONSOLE_PORT) $(DEMO_ARGS)

demo-rmmt: setup
	$(PY) -m sim.forward $(CONSOLE_PORT) -- $(PY) -m sim.rmmt.demo --console-port $(CONSOLE_PORT) $(DEMO_ARGS)

replay-refs: setup
	$(PY) -m sim.isolate -- $(PY) tests/replay/rerecord.py $(REPLAY_ARGS)

clean:
	rm -rf build .pytest_cache .hypothesis
	find . -name __pycache__ -prune -not -path './$(VENV)/*' -exec rm -rf {} +
