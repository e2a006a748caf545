# The README's commands. Each target builds .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST := $(BIN)/python -m pytest -q

.PHONY: demo test test-slow test-all bench lint clean

# First use: a minute or two, so say what is happening and let pip show what it installs.
$(STAMP): pyproject.toml
	@echo "make: setting up $(VENV) (once; about 1-2 minutes)"
	@test -x $(BIN)/python || { echo "make: [1/3] creating the virtual environment $(VENV)"; \
		$(PYTHON) -m venv $(VENV); }
	@echo "make: [2/3] upgrading pip"
	@$(BIN)/python -m pip install --quiet --upgrade pip
	@echo "make: [3/3] installing imageglove and its dependencies (numpy, OpenCV, SciPy, ...)"
	@$(BIN)/python -m pip install --progress-bar on -e '.[test]'
	@touch $(STAMP)
	@echo "make: $(VENV) is ready ('. $(BIN)/activate' puts imageglove on PATH)"

demo: $(STAMP)
	$(BIN)/imageglove demo --out demo-output

# Everything but the end-to-end tests marked slow (make test-all runs those too).
test: $(STAMP)
	$(PYTEST) -m "not slow"

test-slow: $(STAMP)
	$(PYTEST) -m slow

# Every test: the fast ones first, then the slow ones.
test-all: test test-slow

bench: $(STAMP)
	$(BIN)/imageglove bench

lint: $(STAMP)
	@$(BIN)/python -m pip install --quiet 'ruff>=0.5' 'mypy>=1.8' types-PyYAML
	$(BIN)/ruff format --check src tests
	$(BIN)/ruff check src tests
	$(BIN)/mypy

clean:
	rm -rf $(VENV) demo-output
