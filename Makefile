# Walker testbed: `make run` (simulated walking trial) and `make test` on a fresh clone.
# Everything lives in .venv (pip-only ROS 2 Kilted); `make setup` is fast when nothing changed.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

WALKER_VENV ?= $(CURDIR)/.venv
export WALKER_VENV
ENV_FILE := $(WALKER_VENV)/walker_env.sh

.PHONY: help setup run test test-unit lint bench results colcon clean distclean

help:
	@echo "make setup      create/update .venv, build walker_msgs, install walker_testbed (editable)"
	@echo "make run        setup, then one simulated trial: walker-sim + walker-analysis + walker-monitor, recorded"
	@echo "                  to trials/ (tools/run_trial.sh; WALKER_BAG=none: not recorded)"
	@echo "                  WALKER_DURATION=30 WALKER_PARAMS=table5_1 WALKER_MODEL=hunt_crossley ROS_DOMAIN_ID=17"
	@echo "make test       setup, then the test suite (tools/run_tests.sh; WALKER_PYTEST_ARGS='-n auto')"
	@echo "make test-unit  setup, then the fast unit layer only (pytest -m unit: no DDS, nothing slow; < 1 min)"
	@echo "make lint       setup, then ruff (lint, format check) and mypy (tools/lint.sh; WALKER_LINT_FIX=1 fixes)"
	@echo "make bench      setup, then bench/summary.py: one table of every bench (BENCH_ARGS=--quick: minutes)"
	@echo "make results    docs/results/*/RESULT.md from the stored runs (bench/results.py); RESULTS_RUN=<study> reruns one"
	@echo "make colcon     build the repository as a colcon workspace into install/ (needs requirements-dev.txt)"
	@echo "make clean      remove build/, install/, log/ and the set-up stamps; make distclean also removes .venv"
	@echo "Use the nodes by hand: source $(ENV_FILE)"

setup:
	@tools/setup_env.sh

run: setup
	@tools/run_trial.sh

test: setup
	@tools/run_tests.sh

# the fast layer: tests marked unit by test/conftest.py (no DDS, none of the slow ones)
test-unit: setup
	@tools/run_tests.sh -m unit

lint: setup
	@tools/lint.sh

bench: setup
	@set +u; . "$(ENV_FILE)"; set -u; python bench/summary.py $(BENCH_ARGS)

results: setup
	@set +u; . "$(ENV_FILE)"; set -u; python bench/results.py $(if $(RESULTS_RUN),--run $(RESULTS_RUN),)

# Lab-style build: colcon workspace = this repository (walker_testbed) + msg_defs (walker_msgs),
# with the venv as underlay. colcon does not look for packages below a package folder, hence
# the explicit msg_defs base path.
colcon: setup
	@"$(WALKER_VENV)/bin/python" -m pip install -q -r requirements-dev.txt -c constraints.txt
	@set +u; . "$(ENV_FILE)"; set -u; \
	  colcon build --merge-install --base-paths . msg_defs \
	    --build-base build/colcon --install-base install --cmake-args -DBUILD_TESTING=OFF
	@echo "source install/setup.bash (after $(ENV_FILE)) to use the colcon install"

clean:
	rm -rf build install log walker_testbed.egg-info "$(WALKER_VENV)/.walker_stamps"

distclean: clean
	rm -rf "$(WALKER_VENV)"
