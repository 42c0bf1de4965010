# Two commands do everything on a fresh Debian machine: `make bench` and `make test`.
# Both install what is missing first (system packages, .venv, the package) and are cheap to
# rerun once installed.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
APT_PACKAGES := libusb-1.0-0 libgomp1
# the browser test of the leaderboard page (tests/test_report.py); it skips, saying why, only
# where these cannot be installed
BROWSER_PACKAGES := chromium chromium-driver

.PHONY: all install system-deps browser-deps test test-slow test-official bench bench-train bench-long bench-reference bench-robust zoo zoo-check lint lock clean-bench help

all: help

help:
	@echo "make bench   install, generate synthetic data, prep, evaluate with the shipped networks (zoo/), write leaderboards"
	@echo "make bench-train  the same, training every network here at the smoke-test budget (250 steps)"
	@echo "make zoo     (re)build the network zoo: train what zoo/ lacks at its budget (hours; resumable)"
	@echo "make test    install if needed, run the test suite (fast part)"
	@echo "make test-slow  the slow checks: learning, harness end to end, reproducibility across processes"
	@echo "make test-official  our official networks against the official modules (CORRI2P_OFFICIAL_CORRI2P / _DEEPI2P = checkouts)"
	@echo "make bench-long  Tables I and II with 8x the training (2000 steps a network, ~50 min)"
	@echo "make bench-reference  official DeepI2P rows with the reference solver (40 pairs, after make bench)"
	@echo "make bench-robust  Table I's methods on every corrupted (derived) test set (after make bench)"
	@echo "make lint    ruff and the layer contract (import-linter)"
	@echo "make lock   re-resolve the dependencies into requirements.lock"

system-deps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; \
	fi

browser-deps:
	@missing=""; for p in $(BROWSER_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  ( $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing ) \
	    || echo "warning: could not install$$missing; the browser test will be skipped"; \
	fi

LOCK   := requirements.lock

# Every Python package is installed at the exact version of $(LOCK) (pip's constraints file),
# so an install a month from now resolves the same versions (docs/REPRODUCIBILITY.md).
$(STAMP): pyproject.toml $(LOCK)
	@$(MAKE) --no-print-directory system-deps
	@[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -c $(LOCK) --upgrade pip setuptools
	# torch is pinned to 2.13.0 (CPU wheel on local disk) in pyproject.toml; installing it
	# first keeps any later resolution from pulling a CUDA build.
	$(PY) -m pip install -q -c $(LOCK) torch==2.13.0
	$(PY) -m pip install -q -c $(LOCK) -e '.[dev,fast]'
	@touch $(STAMP)

# Re-resolve pyproject.toml's dependencies in a fresh environment and write $(LOCK) (run it
# after changing a dependency; tests/test_lock.py fails until then).
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q --upgrade pip setuptools
	.venv-lock/bin/python -m pip install -q torch==2.13.0
	.venv-lock/bin/python -m pip install -q -e '.[dev,fast]'
	.venv-lock/bin/python -m corri2p.lockfile write
	rm -rf .venv-lock
	@echo "wrote $(LOCK); reinstall with: make install"

install: $(STAMP)

# The fast suite (every module; the long learning, end-to-end and cross-process checks are
# marked slow and run by `make test-slow`, which .ci/run runs after it).
test: install browser-deps
	$(PY) -m pytest -m "not slow and not official"

test-slow: install
	$(PY) -m pytest -m slow

# Parity with the official code: CORRI2P_OFFICIAL_CORRI2P and CORRI2P_OFFICIAL_DEEPI2P name
# checkouts of rsy6318/CorrI2P and lijx10/DeepI2P (no official code is in this repository);
# a test whose checkout is not given skips, saying why. About 4 minutes on 2 cores.
test-official: install
	$(PY) -m pytest -m official -rs -s tests/test_official_parity.py

# The main job on the embedded synthetic data: every method on synthetic KITTI, Table I on
# synthetic nuScenes. Each step is cached; a rerun with nothing changed takes seconds.
# The networks come from the shipped zoo (zoo/) where an entry's config, data fingerprint and
# network version match and the code reproduces its probes (docs/ZOO.md); any other network
# is trained here at the bench's budget.
bench: install
	$(PY) benchmark/run.py --preset default
	$(PY) benchmark/run.py --preset nuscenes

# As `make bench`, with every network trained here at the smoke-test budget (no zoo).
bench-train: install
	$(PY) benchmark/run.py --preset default networks=train
	$(PY) benchmark/run.py --preset nuscenes networks=train

# Train what the zoo lacks at the zoo's budget (zoo/zoo.yaml) and export it into zoo/; hours on
# 2 cores, resumable (rerun to continue). `make zoo-check` fails while an entry is stale.
zoo: install
	$(PY) benchmark/zoo.py build

zoo-check: install
	$(PY) benchmark/zoo.py check

# Tables I and II on synthetic KITTI with the networks they need (corri2p, corri2p_desc, deepi2p)
# trained longer than `make bench`: a bench preset (corri2p/configs/bench/long-<steps>.yaml).
# `long-2000` (default, 47 minutes on 2 cores) writes leaderboards/synth-kitti-2000steps/;
# `make bench-long PRESET=long-4000` the 4000-step run (about 75 minutes).
PRESET ?= long-2000
bench-long: install
	$(PY) benchmark/run.py --preset $(PRESET)

# DeepI2P (2D, 3D) under the official protocol with the faithful reference inverse projection
# beside the fast solver, on the first 40 synthetic KITTI test pairs (the reference solver takes
# 5 s a pair in 2D, 35 s in 3D on average, up to 160 s); reuses `make bench`'s networks: leaderboards/synth-kitti-reference/.
bench-reference: install
	$(PY) benchmark/run.py --preset reference

# Table I's methods on every derived (corrupted) test set of synthetic KITTI, with the zoo's
# networks (docs/ROBUSTNESS.md; after make bench, which it reuses)
bench-robust: install
	$(PY) benchmark/run.py --preset robust

# ruff, and the layer contract of pyproject.toml (tests/test_layers.py checks it in make test)
lint: install
	$(VENV)/bin/ruff check corri2p prep benchmark tests
	$(VENV)/bin/lint-imports
