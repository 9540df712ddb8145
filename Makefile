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

.PHONY: setup sysdeps lcmgen test test-fast bench demo demo-rmmt replay-refs clean help browser-deps

help:
	@echo "make setup   - create .venv, install pinned deps, generate LCM bindings"
	@echo "make sysdeps - Debian packages some tests need (nftables; as root, CI runs it)"
	@echo "make test    - run the whole test suite (inside an isolated network namespace)"
	@echo "make bench   - run every benchmark and print figures against baselines"
	@echo "make demo    - run the simulated team end to end and record an LCM log"
	@echo "make demo-rmmt - scripted thermal scan (>= 100 tiles) through the real daemons; dataset + CSV"
	@echo "make replay-refs - re-record the process-replay logs in tests/data/replay"
	@echo "               (REPLAY_ARGS=--references: only the reference outputs)"
	@echo "make clean   - remove build output (keeps .venv)"
	@echo "make browser-deps - install the Debian packages the browser tests need (root or sudo)"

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

# Debian packages the tests use beyond Python: nftables (`nft`) for the 20 % datagram-loss
# test inside the test namespace (this kernel has no netem qdisc). Without it that test
# says why and is skipped, except under CI, where it fails.
SYSDEPS := nftables
sysdeps:
	@if command -v nft >/dev/null 2>&1; then echo "sysdeps: nftables present"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(SYSDEPS); \
	else echo "sysdeps: as root, run: apt-get install $(SYSDEPS)"; exit 1; fi

test: setup
	$(PY) -m sim.isolate -- $(PY) -m pytest $(PYTEST_ARGS)

bench: setup
	$(PY) -m sim.isolate -- $(PY) -m bench $(BENCH_ARGS)

demo: setup
	$(PY) -m sim.isolate -- $(PY) -m mrobot_launch.demo $(DEMO_ARGS)

demo-rmmt: setup
	$(PY) -m sim.isolate -- $(PY) -m sim.rmmt.demo $(DEMO_ARGS)

# Debian packages of the browser tests (tests/console): headless Chromium, driven by
# Playwright from the tests (never `playwright install`); .ci/run installs the same.
BROWSER_DEBS := chromium fonts-dejavu-core
browser-deps:
	@if command -v chromium >/dev/null; then echo "chromium present: $$(chromium --version)"; else \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -q && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $(BROWSER_DEBS); fi

replay-refs: setup
	$(PY) -m sim.isolate -- $(PY) tests/replay/rerecord.py $(REPLAY_ARGS)

clean:
	rm -rf build .pytest_cache .hypothesis
	find . -name __pycache__ -prune -not -path './$(VENV)/*' -exec rm -rf {} +
