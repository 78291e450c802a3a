# Two commands on a fresh machine:  `make repro` (the main job)  and  `make test` (the test suite).
# TORCH_SPEC picks the torch build: the default is the CPU build; a CUDA user passes their own, e.g.
#   make repro TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
TORCH_SPEC ?= torch==2.13.0
PYTHON ?= python3
VENV := .venv
BIN := $(abspath $(VENV)/bin)
export PATH := $(BIN):$(PATH)

.PHONY: setup repro test test-portability bench gpu-check

# Creates .venv and (re)installs only when requirements.txt or TORCH_SPEC changed.
setup:
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@want="$(TORCH_SPEC) $$(sha256sum requirements.txt | cut -d' ' -f1)"; \
	if [ "$$(cat $(VENV)/.installed 2>/dev/null)" != "$$want" ]; then \
	  $(BIN)/pip install -q $(TORCH_SPEC) && $(BIN)/pip install -q -r requirements.txt && \
	  echo "$$want" > $(VENV)/.installed; \
	fi
	@command -v g++ >/dev/null || echo "note: no g++ on PATH, so the CPU loss kernels run as torch ops (slower, same losses); apt-get install g++"

repro: setup
	@start=$$(date +%s); python -m bss.graph && dvc repro && python -m bss.report.timings && python -m bss.report.documents && \
	echo "Done in $$(( $$(date +%s) - start )) s (stages that ran: reports/timings.md). Tables: reports/tables/ (all four in reports/README.md); figures: reports/figures/"

# The blocks of README.md and docs/ that state what the reports measured (bss/report/documents.py).
.PHONY: docs
docs: setup
	python -m bss.report.documents

# Two pytest workers, each taking whole files (--dist loadfile: a module's fixtures stay in one process). Much of
# the suite waits on process start-up and DVC, one core at a time, so two workers finish it ~1.6x sooner on
# 2 cores; a training test then sees the other worker's core busy and trains on one thread, a case the
# thresholds hold at (make test-portability).
test: setup
	python -m pytest -q -n 2 --dist loadfile tests

# The suite at 1 and 2 threads, with numpy's and torch's SIMD dispatch at their defaults and at their baselines
# (about 4x `make test`), and reports/test_margins.md: how close each threshold on a training outcome came.
test-portability: setup
	python tests/portability.py

bench: setup
	python -m bench

# Training stages' wall times, start-up and compilation included, for the code of commit OLD against HEAD, taking
# turns stage by stage on this checkout's inputs (bench/stage_walls.py -> reports/stage_walls.csv). About the time
# of those stages in both versions: ~35 min for the default six on 2 cores.
OLD ?= 47f8641
.PHONY: stage-walls
stage-walls: setup
	python -m bench.stage_walls --old $(OLD)

# What a GPU user needs to know first, in about 8 minutes on one H100 (README, "Benchmarks"): reports/gpu.json.
# Without CUDA it says so and runs its CPU path (one step of each training kind at a small size).
gpu-check: setup
	python -m bench.gpu_check

# Seed spread (README, "Using the graph"): each seed N in SEEDS becomes the DVC experiment seedN, one at a time
# (seed 0, params.yaml's, is the committed run), then reports/seeds.csv and reports/seeds.md: mean ± sd over
# the seeds and a verdict per claimed gain. About len(SEEDS) x the training part of `make repro`, or after a commit
# len(SEEDS) x the stages it changed (the others come from DVC's run cache).
# `make seeds SEEDS="1 2 3"` after the default runs seed 3 alone; `make seeds SEEDS=` only rewrites the tables.
SEEDS ?= 1 2
.PHONY: seeds
seeds: setup
	python -m stages.seeds --seeds $(SEEDS) && python -m bss.report.documents

# The paper's configuration on the CPU: every stage through `dvc repro` with profiles/paper.yaml on
# full-size fixtures in the real layouts (only step counts, split caps and checkpoint cadence overridden), then
# reports/scale.md and reports/scale.csv: per stage peak memory, seconds per step, prepared bytes per item, and the
# full paper profile extrapolated (disk, CPU hours, GPU hours from reports/gpu.json); its wall time is in reports/scale.md.
.PHONY: paper-dryrun
paper-dryrun: setup
	python -m bench.paper_dryrun
