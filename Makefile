# Two commands on a fresh machine:  `make repro` (the main job)  and  `make test` (the test suite).
# TORCH_SPEC picks the torch build: the default is the CPU build; a CUDA user passes their own, e.g.
#   make repro TORCH_SPEC="torch==2.13.0 --index-url <your CUDA wheel index>"
TORCH_SPEC ?= torch==2.13.0
PYTHON ?= python3
VENV := .venv
BIN := $(abspath $(VENV)/bin)
export PATH := $(BIN):$(PATH)

.PHONY: setup repro test test-portability bench

# Creates .venv and (re)installs only when requirements.txt or TORCH_SPEC changed.
setup:
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@want="$(TORCH_SPEC) $$(sha256sum requirements.txt | cut -d' ' -f1)"; \
	if [ "$$(cat $(VENV)/.installed 2>/dev/null)" != "$$want" ]; then \
	  $(BIN)/pip install -q $(TORCH_SPEC) && $(BIN)/pip install -q -r requirements.txt && \
	  echo "$$want" > $(VENV)/.installed; \
	fi

repro: setup
	@start=$$(date +%s); dvc repro && python -m bss.report.timings && \
	echo "Done in $$(( $$(date +%s) - start )) s (stages that ran: reports/timings.csv). Tables: reports/tables/ (all four in reports/README.md); figures: reports/figures/"

test: setup
	python -m pytest -q tests

# The suite at 1 and 2 threads, with numpy's and torch's SIMD dispatch at their defaults and at their baselines
# (about 4x `make test`), and reports/test_margins.md: how close each threshold on a training outcome came.
test-portability: setup
	python tests/portability.py

bench: setup
	python -m bench

# Seed spread (README, "Using the graph"): each seed N in SEEDS becomes the DVC experiment seedN, one at a time
# (seed 0, params.yaml's, is the committed run), then reports/seeds.csv and reports/seeds.md: mean ± sd over
# the seeds and a verdict per claimed gain. About len(SEEDS) x the training part of `make repro`.
# `make seeds SEEDS="1 2 3"` after the default runs seed 3 alone; `make seeds SEEDS=` only rewrites the tables.
SEEDS ?= 1 2
.PHONY: seeds
seeds: setup
	python -m stages.seeds --seeds $(SEEDS)
