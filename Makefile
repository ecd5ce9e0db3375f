# make demo: set up manami alone (no robot hardware stacks) and run the robot with a simulated participant.
# make test: set up the whole test set (dev, bus-tools, experiments, security, robot), lint, type-check and
# run all tests.
# make check: lint and the tests that start no process (the fast tier, about two minutes).
# make docs: build the manual (docs/, mkdocs.yml) as a website into site/; make test builds it with --strict too.
# make lock: refresh uv.lock (every dependency, with hashes) on purpose; review its diff (docs/development.md: "Upgrading a dependency").
# make image: build the container image for amd64 and arm64 with podman and run the robot in it (slow; as root).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.manami-installed
DEMO_STAMP := $(VENV)/.manami-demo-installed
TEST_EXTRAS := dev,bus-tools,experiments,security,robot
PYTEST_ARGS ?=
# the upgrade `make lock` makes: every package to its newest allowed release, or PACKAGE=name alone
PACKAGE ?=
IMAGE_ARGS ?=

.PHONY: setup test check lint docs lock demo bench image clean

setup: $(STAMP)

# the whole test set; it holds the demo's too
$(STAMP): pyproject.toml uv.lock deploy/uv-requirements.txt deploy/setup-dev.sh deploy/apt-packages.txt
	bash deploy/setup-dev.sh "$(PYTHON)" "$(VENV)" "$(TEST_EXTRAS)"
	touch $@ $(DEMO_STAMP)

$(DEMO_STAMP): pyproject.toml uv.lock deploy/uv-requirements.txt deploy/setup-dev.sh deploy/apt-packages.txt
	bash deploy/setup-dev.sh "$(PYTHON)" "$(VENV)" ""
	touch $@

# ruff (lint and format check), mypy (all of protocol/ and services/, strict on protocol/ and services/learner/) and
# import-linter (the layering contracts): configs in pyproject.toml
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache

test: lint
	$(BIN)/python -m pytest $(PYTEST_ARGS)

check: lint
	$(BIN)/python -m pytest -m "not process" $(PYTEST_ARGS)

# the site offline, with its search box; tests/test_docs_site.py (in make test) builds it with --strict
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# no set-up first: its uv sync --locked refuses the very pyproject.toml change that wants a new lock
lock:
	PYTHON="$(PYTHON)" bash deploy/lock.sh $(PACKAGE)

demo: $(DEMO_STAMP)
	$(BIN)/manami up --steps 30 --data data/demo

bench: $(STAMP)
	$(BIN)/python -m bench

image: $(STAMP)
	PYTHON=$(BIN)/python bash deploy/check-image.sh $(IMAGE_ARGS)

clean:
	rm -rf $(VENV) data site .pytest_cache
