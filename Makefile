# The two commands of the README:
#   make repro   set up .venv if missing, install, run the DVC pipeline on built-in data
#   make test    set up .venv if missing, install, run the default test suite
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
export PATH := $(abspath $(BIN)):$(PATH)

.PHONY: setup repro test test-slow lint format

setup: $(VENV)/.installed

# The training stack and the test tools. pyproject.toml gives torch and torchvision as
# ranges; constraints.txt pins the tested torch==2.14.1 / torchvision==0.29.1, which pip
# (not uv/poetry) takes from the machine's local wheel store where one exists.
# torch 2.14.1's wheel brings CUDA libraries: a new environment takes about 7 GB, so
# creating one stops at once, naming the folder, where less than INSTALL_FREE_GB is free
# (pip would fail half-way with "No space left on device").
INSTALL_FREE_GB ?= 8
$(VENV)/.installed: pyproject.toml constraints.txt
	@test -x $(BIN)/python || { \
	  free_kb=$$(df -Pk . | awk 'NR==2 {print $$4}'); \
	  if [ "$$free_kb" -lt $$(( $(INSTALL_FREE_GB) * 1048576 )) ]; then \
	    echo "make setup: $$(( free_kb / 1048576 )) GB free in $(CURDIR); a new environment" \
	      "needs about 7 GB (INSTALL_FREE_GB=$(INSTALL_FREE_GB)): free some space first" >&2; \
	    exit 1; fi; \
	  $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[train,dev]' -c constraints.txt
	@# The .pyc files pip would write, on every core instead of pip's one (about 100 s of
	@# a 150 s install on 2 cores). They must be there: without them a machine that sets
	@# PYTHONDONTWRITEBYTECODE compiles torch and the rest again in every process. As under
	@# pip, files that do not compile on this Python (torch's py312 test helpers) are
	@# skipped (-qq: quietly; || true: compileall's exit status 1 for them).
	@$(BIN)/python -m compileall -qq -j 0 $(VENV)/lib || true
	@touch $@

repro: setup
	$(BIN)/dvc repro

test: setup
	$(BIN)/pytest

test-slow: setup
	$(BIN)/pytest -m slow

lint: setup
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools

format: setup
	$(BIN)/ruff format src tests benchmarks tools
	$(BIN)/ruff check --fix src tests benchmarks tools
