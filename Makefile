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

.PHONY: setup demo test lint format bench clean-venv pretrained pretrained-xyzn real-roots pretrained-legacy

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
# the real cells' training roots (the real pose prior from ../shared/real-annotations, all
# six bin classes and sizes beyond them, full/drafted/flanged/dark bins, other scanners) and
# the calibration root (each skipped once complete: the .simulated marker), fine-tune the
# first model (its file from git history, commit b2e0be3; make pretrained-legacy trains
# it again) on them, calibrate (best.calibration.json), and
# measure the held-out conditions (bench/bench_conditions.py, docs/bench/conditions.md).
# About 100 minutes on 2 CPU cores (simulation 12, training 35, calibration 30, the
# conditions 25); run it again to continue an interrupted run (--resume).
PRETRAINED_RUN ?= runs/real
pretrained: real-roots
	$(BIN)/binpose train data/real/train data/real/train_dr --out $(PRETRAINED_RUN) \
		--head 24 --channels xyzin --epochs 16 --seed 0 --init runs/pretrained-v1.pt --resume
	$(BIN)/binpose calibrate $(PRETRAINED_RUN)/binsym9d-l2/best.pt --data data/real/calib
	$(BIN)/python bench/bench_conditions.py --checkpoint $(PRETRAINED_RUN)/binsym9d-l2/best.pt
	sha256sum $(PRETRAINED_RUN)/binsym9d-l2/best.pt

# The positions-only companion (binpose/models/pretrained-xyzn.md): the same roots and
# recipe with channels xyzn (X, Y, Z and normals, no intensity), started from the first
# model's filters for those channels; then its own calibration. About 70 minutes.
COMPANION_RUN ?= runs/real-xyzn
pretrained-xyzn: real-roots
	$(BIN)/binpose train data/real/train data/real/train_dr --out $(COMPANION_RUN) \
		--head 24 --channels xyzn --epochs 16 --seed 0 --init runs/pretrained-v1.pt --resume
	$(BIN)/binpose calibrate $(COMPANION_RUN)/binsym9d-l2/best.pt --data data/real/calib
	sha256sum $(COMPANION_RUN)/binsym9d-l2/best.pt

# The real cells' simulated roots and the first model (the init of both recipes above).
real-roots: setup
	test -f data/real/train/.simulated || { $(BIN)/binpose data simulate --preset real-train \
		--out data/real/train --scenes 500 --scans-per-scene 20 --width 258 --height 193 \
		--seed 11 --overwrite --quiet && touch data/real/train/.simulated; }
	test -f data/real/train_dr/.simulated || { $(BIN)/binpose data simulate \
		--preset real-train-dr --out data/real/train_dr --scenes 150 --scans-per-scene 20 \
		--width 258 --height 193 --seed 12 --overwrite --quiet && touch data/real/train_dr/.simulated; }
	test -f data/real/calib/.simulated || { $(BIN)/binpose data simulate --preset real-train \
		--out data/real/calib --scenes 80 --scans-per-scene 10 --width 258 --height 193 \
		--seed 9200 --overwrite --quiet && touch data/real/calib/.simulated; }
	test -f runs/pretrained-v1.pt || { mkdir -p runs && git show \
		b2e0be3:binpose/models/pretrained.pt > runs/pretrained-v1.pt.tmp \
		&& mv runs/pretrained-v1.pt.tmp runs/pretrained-v1.pt; }

# The first shipped model (binpose 0.1.0's, the init of make pretrained): simulate
# the recipe's training roots, its held-out root and the calibration root (each skipped once
# complete: the .simulated marker), train, evaluate, calibrate (best.calibration.json).
# About 75 minutes on 2 CPU cores; run it again to continue an interrupted run (--resume).
LEGACY_RUN ?= runs/pretrained
pretrained-legacy: setup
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
	$(BIN)/binpose train data/recipe/train data/recipe/train_dr --out $(LEGACY_RUN) \
		--head 24 --channels xyzin --epochs 45 --seed 0 --resume
	$(BIN)/binpose evaluate $(LEGACY_RUN)/binsym9d-l2/best.pt --data data/recipe/test \
		--refine icp --out $(LEGACY_RUN)/evaluation
	$(BIN)/binpose calibrate $(LEGACY_RUN)/binsym9d-l2/best.pt --data data/recipe/calib
	sha256sum $(LEGACY_RUN)/binsym9d-l2/best.pt

clean-venv:
	rm -rf $(VENV)
