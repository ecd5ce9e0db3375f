# make demo: set up and run the robot with a simulated participant.  make test: set up and run all tests.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.manami-installed
PYTEST_ARGS ?=

.PHONY: setup test demo bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml deploy/setup-dev.sh deploy/apt-packages.txt
	bash deploy/setup-dev.sh "$(PYTHON)" "$(VENV)"
	touch $@

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

demo: $(STAMP)
	$(BIN)/manami up --steps 30 --data data/demo

bench: $(STAMP)
	$(BIN)/python -m bench

clean:
	rm -rf $(VENV) data .pytest_cache
