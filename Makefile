# binpose: the two commands a newcomer needs are `make demo` and `make test`.
# Setup creates .venv in the repository root and installs the project (editable, with
# the dev extra: every extra of pyproject.toml and the test and lint tools). It is skipped
# when .venv already holds an install of the current pyproject.toml (a stamp keyed on its
# SHA-256).

PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
HASH   := $(shell sha256sum pyproject.toml | cut -c1-16)
STAMP  := $(VENV)/.installed-$(HASH)

.PHONY: setup demo test lint format bench clean-venv pretrained

setup: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (binpose needs Python 3.11)"; exit 1; }
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@rm -f $(VENV)/.installed-*
	@touch $(STAMP)
	@echo "binpose installed in $(VENV)"

demo: setup
	$(BIN)/binpose demo

# the README's test command (what CI runs): lint first (ruff check, ruff format --check,
# mypy), then the whole test suite
test: lint
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# The shipped pretrained model (binpose/models/pretrained.md says how it was made): simulate
# the recipe's training roots, its held-out root and the calibration root (each skipped once
# complete: the .simulated marker), train, evaluate, calibrate (best.calibration.json).
# About 75 minutes on 2 CPU cores; run it again to continue an interrupted run (--resume).
PRETRAINED_RUN ?= runs/pretrained
pretrained: setup
	test -f data/recipe/train/.simulated || { $(BIN)/binpose data simulate --preset recipe-train \
		--out data/recipe/train --scenes 500 --scans-per-scene 20 --width 258 --height 193 \
		--seed 1 --overwrite && touch data/recipe/train/.simulated; }
	test -f data/recipe/train_dr/.simulated || { $(BIN)/binpose data simulate \
		--preset recipe-train --noise-scale-range 0.5 2.0 --out data/recipe/train_dr \
		--scenes 100 --scans-per-scene 20 --width 258 --height 193 --seed 2 --overwrite \
		&& touch data/recipe/train_dr/.simulated; }
	test -f data/recipe/test/.simulated || { $(BIN)/binpose data simulate --preset held-out \
		--out data/recipe/test --scenes 30 --scans-per-scene 10 --width 258 --height 193 \
		--seed 9001 --overwrite && touch data/recipe/test/.simulated; }
	test -f data/recipe/calib/.simulated || { $(BIN)/binpose data simulate --preset held-out \
		--out data/recipe/calib --scenes 60 --scans-per-scene 10 --width 258 --height 193 \
		--seed 9100 --overwrite && touch data/recipe/calib/.simulated; }
	$(BIN)/binpose train data/recipe/train data/recipe/train_dr --out $(PRETRAINED_RUN) \
		--head 24 --channels xyzin --epochs 45 --seed 0 --resume
	$(BIN)/binpose evaluate $(PRETRAINED_RUN)/binsym9d-l2/best.pt --data data/recipe/test \
		--refine icp --out $(PRETRAINED_RUN)/evaluation
	$(BIN)/binpose calibrate $(PRETRAINED_RUN)/binsym9d-l2/best.pt --data data/recipe/calib
	sha256sum $(PRETRAINED_RUN)/binsym9d-l2/best.pt

clean-venv:
	rm -rf $(VENV)
