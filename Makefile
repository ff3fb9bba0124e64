# Two entry points: `make run` (the main job: a real training run and its learning curve)
# and `make test` (the test suite). Both create .venv on first use and are fast afterwards.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
RUN_DIR ?= runs/hopper-qntrpo
RUN_STEPS ?= 300000

.PHONY: run test install bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet -e '.[test,sb3,ray]'
	touch $(STAMP)

bench: $(STAMP)
	$(BIN)/python -m bench --name local

run: $(STAMP)
	$(BIN)/qntrpo train --env Hopper-v5 --algo qntrpo --total-steps $(RUN_STEPS) --seed 0 \
		--batch-size 5000 --n-workers 2 --fisher-fraction 0.2 --out $(RUN_DIR) --overwrite
	$(BIN)/qntrpo evaluate $(RUN_DIR) --episodes 5
	$(BIN)/qntrpo plot $(RUN_DIR) --out $(RUN_DIR)/learning-curve.png
	@echo "learning curve: $(RUN_DIR)/learning-curve.png"

test: $(STAMP)
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs
