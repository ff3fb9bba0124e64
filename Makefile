# Entry points: `make run` (the main job: a real training run and its learning curve), `make test` (the
# test suite; `make test-release` its long torture tests), `make check` (lint, format and type
# checks) and `make docs` (the documentation site). Each creates .venv on first use and installs only
# what it needs; with .venv up to date they start at once.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
RUN_DIR ?= runs/hopper-qntrpo
RUN_STEPS ?= 300000

.PHONY: run test test-release check docs bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# One stamp per set of extras: `make run` installs the package alone, `make test` adds what the tests use
# (pytest and hypothesis, sb3-contrib for the peer, Ray for the cluster tests, EnvPool for its backend),
# `make check` the linters. Every install takes the exact versions of constraints.txt (the CPU torch).
PIP_INSTALL := $(BIN)/pip install --quiet -c constraints.txt
$(VENV)/.installed-run: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP_INSTALL) -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP_INSTALL) -e '.[test,sb3,ray,tensorboard,video,zoo,envpool,minatar]'
	touch $@

$(VENV)/.installed-check: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP_INSTALL) -e '.[dev]'
	touch $@

$(VENV)/.installed-docs: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP_INSTALL) -e '.[docs]'
	touch $@

run: $(VENV)/.installed-run
	$(BIN)/qntrpo train --env Hopper-v5 --algo qntrpo --total-steps $(RUN_STEPS) --seed 0 \
		--out $(RUN_DIR) --overwrite
	$(BIN)/qntrpo evaluate $(RUN_DIR) --episodes 5
	$(BIN)/qntrpo plot $(RUN_DIR) --out $(RUN_DIR)-learning-curve.png
	@echo "learning curve: $(RUN_DIR)-learning-curve.png"

# `make test` is the suite CI runs; `make test-release` the long torture tests kept out of it (dozens of
# SIGKILLs of a sweep and of a run, a real full tmpfs), run before a release.
test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q -m "not release" -n 2 --dist loadgroup

test-release: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q -m release

check: $(VENV)/.installed-check
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# The documentation site (mkdocs.yml) into site/, every warning an error: a broken link or a docstring
# mkdocstrings cannot read fails the build.
docs: $(VENV)/.installed-docs
	$(BIN)/mkdocs build --strict

bench: $(VENV)/.installed-test
	$(BIN)/python -m bench --name local

clean:
	rm -rf $(VENV) runs site
