# Two commands do everything on a fresh Debian machine: `make bench` and `make test`.
# Both install what is missing first (system packages, .venv, the package) and are cheap to
# rerun once installed.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
APT_PACKAGES := libusb-1.0-0 libgomp1

.PHONY: all install system-deps test test-slow bench bench-long lint lock clean-bench help

all: help

help:
	@echo "make bench   install, generate synthetic data, prep, train, evaluate, write leaderboards"
	@echo "make test    install if needed, run the test suite (fast part)"
	@echo "make test-slow  the slow checks: learning, harness end to end, reproducibility across processes"
	@echo "make bench-long  Tables I and II with 8x the training (2000 steps a network, ~50 min)"
	@echo "make lint    ruff"
	@echo "make lock   re-resolve the dependencies into requirements.lock"

system-deps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; \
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
test: install
	$(PY) -m pytest -m "not slow"

test-slow: install
	$(PY) -m pytest -m slow

# The main job on the embedded synthetic data: every method on synthetic KITTI, Table I on
# synthetic nuScenes. Each step is cached; a rerun with nothing changed takes seconds.
bench: install
	$(PY) benchmark/run.py --methods all --dataset synth-kitti
	$(PY) benchmark/run.py --methods table1 --dataset synth-nuscenes

# Tables I and II on synthetic KITTI with the networks they need (corri2p, corri2p_desc, deepi2p)
# trained longer than `make bench`: LONG_EPOCHS epochs of 25 steps of 8 (default 80: 2000 steps,
# 8x `make bench`) at a constant lr; DeepI2P halves it at 80 % of the run, as at epoch 20 of the
# paper's 25. Registration emerges there (leaderboards/perf/curve.md). Writes
# leaderboards/synth-kitti-<steps>steps/ (with -<methods> appended when LONG_METHODS is not
# the default, so a partial run never rewrites a full one); 47 minutes on 2 cores at the default.
# `make bench-long LONG_EPOCHS=160` is the 4000-step run (about 75 minutes).
LONG_EPOCHS  ?= 80
LONG_METHODS ?= table1 table2
LONG_NETS    := corri2p corri2p_desc deepi2p
LONG_STEPS   := $(shell echo $$(( $(LONG_EPOCHS) * 25 )))
LONG_TAG     := $(if $(filter-out table1 table2,$(LONG_METHODS))$(filter-out $(LONG_METHODS),table1 table2),-$(shell echo $(LONG_METHODS) | tr ' ' '-'))
LONG := $(foreach n,$(LONG_NETS),net.$(n).epochs=$(LONG_EPOCHS) \
	  net.$(n).val.every_epochs=$(shell echo $$(( $(LONG_EPOCHS) / 4 )))) \
	net.corri2p.lr_step_epochs=$(LONG_EPOCHS) net.corri2p_desc.lr_step_epochs=$(LONG_EPOCHS) \
	net.deepi2p.lr_step_epochs=$(shell echo $$(( $(LONG_EPOCHS) * 4 / 5 )))
bench-long: install
	$(PY) benchmark/run.py --methods $(LONG_METHODS) --dataset synth-kitti \
	  --leaderboards leaderboards/synth-kitti-$(LONG_STEPS)steps$(LONG_TAG) $(LONG)

lint: install
	$(VENV)/bin/ruff check corri2p prep benchmark tests
