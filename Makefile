# The two commands of the README:  `make reproduce`  (full paper-scale run)  and  `make test`.
# Both create the virtual environment at .venv first; re-running is quick when nothing changed.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# the workflow's jobs call `cdprl`: put the venv first on PATH for every target
export PATH := $(CURDIR)/$(BIN):$(PATH)
CORES ?= 2
CONFIG ?= config/config.yaml
# the learned-compensation design, run on the lab half of the workflow beside the paper-faithful run: its
# own outdir (the overlay's `outdir`), recordings, 5 trainings, test line and held-out lab lines
DESIGN ?= config/designs/gain_constant.yaml
DESIGN_OUT ?= results/designs/gain_constant
DESIGN_RUN = --configfile $(CONFIG) $(DESIGN) config/study_lab_only.yaml
# `make record PARTIAL=--partial` records a run done by stage targets (docs/results/paper/)
PARTIAL ?=
# `make reproduce ADOPT=docs/results/paper/outputs ADOPT_DESIGN=docs/results/paper/designs/gain_constant/outputs`:
# each training copies the record's policy where it is this very training (cdprl.adopt), else trains
ADOPT ?=
ADOPT_DESIGN ?=

.PHONY: env reproduce record record-continue record-save record-stacked quick ci-run test probes lint format bench bless clean

env: $(STAMP)

$(STAMP): envs/requirements.txt pyproject.toml setup.py src/cdprl/drives.pyx
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found (Python 3.11 is required)"; exit 1; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip==24.3.1
	$(BIN)/python -m pip install -q -r envs/requirements.txt
	$(BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

reproduce: env
	$(BIN)/snakemake --cores $(CORES) --configfile $(CONFIG) $(if $(ADOPT),--config adopt_trainings=$(ADOPT))
	$(BIN)/snakemake --cores $(CORES) $(DESIGN_RUN) $(if $(ADOPT_DESIGN),--config adopt_trainings=$(ADOPT_DESIGN)) \
	  -- $(DESIGN_OUT)/tables/lab_table.csv \
	  $(DESIGN_OUT)/tables/generalisation.csv
	$(BIN)/snakemake --configfile $(CONFIG) --report results/report.html

record: env  # the results record of `make reproduce`: the paper-faithful run, then the design (lab half)
	$(BIN)/cdprl record --from results --to docs/results/paper --configfile $(CONFIG) $(PARTIAL)
	$(BIN)/cdprl record --from $(DESIGN_OUT) --to docs/results/paper/designs/$(notdir $(DESIGN_OUT)) \
	  --partial $(DESIGN_RUN)

# the committed record's run, continued across sittings and machines (docs/record.md "Trainings carry over"):
# `make record-continue` runs `make reproduce` against the record in the background, detached from the
# shell (finished trainings copied, carried ones resumed, the rest trained; the paper-faithful run first,
# the design after it); `make record-save` records every training's progress, ready to commit
RECORD := docs/results/paper
SEEDS := 0 1 2 3 4
OUT_DATASETS := $(foreach d,linear circular combined,results/sim/datasets/$(d).h5) results/lab/dataset.h5
POLICIES := $(foreach p,linear circular combined,$(foreach s,$(SEEDS),results/sim/policies/$(p)/seed$(s)/policy.safetensors)) \
  $(foreach s,$(SEEDS),results/lab/policies/experiment/seed$(s)/policy.safetensors)
DESIGN_POLICIES := $(foreach s,$(SEEDS),$(DESIGN_OUT)/lab/policies/experiment/seed$(s)/policy.safetensors)
CONTINUE_LOG := results/logs/record-continue.log

record-continue: env
	@mkdir -p $(dir $(CONTINUE_LOG))
	@if pgrep -f "bin/snakemake .*--cores" >/dev/null; then echo "error: a snakemake run is already going (pgrep -f 'bin/snakemake .*--cores')"; exit 1; fi
	setsid nohup $(MAKE) --no-print-directory reproduce ADOPT=$(RECORD)/outputs \
	  ADOPT_DESIGN=$(RECORD)/designs/$(notdir $(DESIGN_OUT))/outputs > $(CONTINUE_LOG) 2>&1 < /dev/null &
	@echo "running in the background on $(CORES) cores; log: $(CONTINUE_LOG); save with: make record-save"

record-save: env
	$(MAKE) --no-print-directory record PARTIAL=--partial
	@echo "ready to commit: git add $(RECORD) && git commit"

# on a machine with a GPU (a CUDA torch, envs/requirements-cuda.txt): the data, then every training the
# record lacks in one process with its networks stacked (cdprl train-stacked), then `make record-continue`
# finds them at their last epoch; DEVICE=cpu stacks on the CPU (docs/benchmarks.md: no faster there)
DEVICE ?= cuda
STACK_JOBS := results/logs/train-stacked.jobs
record-stacked: env
	$(BIN)/snakemake --cores $(CORES) --configfile $(CONFIG) -- $(OUT_DATASETS)
	$(BIN)/snakemake --cores $(CORES) $(DESIGN_RUN) -- $(DESIGN_OUT)/lab/dataset.h5
	@mkdir -p $(dir $(STACK_JOBS))
	{ $(BIN)/snakemake -n -p --configfile $(CONFIG) --config adopt_trainings=$(RECORD)/outputs -- $(POLICIES); \
	  $(BIN)/snakemake -n -p $(DESIGN_RUN) --config adopt_trainings=$(RECORD)/designs/$(notdir $(DESIGN_OUT))/outputs \
	  -- $(DESIGN_POLICIES); } | grep 'cdprl train ' > $(STACK_JOBS) || true
	$(BIN)/cdprl train-stacked --commands $(STACK_JOBS) --set device=$(DEVICE)

quick: env
	$(BIN)/snakemake --cores $(CORES) --configfile config/quick.yaml
	$(BIN)/snakemake --configfile config/quick.yaml --report results/quick/report.html

test: env
	$(BIN)/python -m pytest -q

probes: env  # README "Reliability": the probes table, generated from tests/probes.py and the probe tests
	$(BIN)/python tests/probes.py --write

lint: env
	$(BIN)/ruff check src tests
	$(BIN)/ruff format --check src tests
	$(BIN)/snakefmt --check Snakefile workflow/rules
	$(BIN)/snakemake --lint --configfile config/ci.yaml

format: env
	$(BIN)/ruff format src tests
	$(BIN)/ruff check --fix src tests
	$(BIN)/snakefmt Snakefile workflow/rules

bench: env
	$(BIN)/cdprl bench all --json

# Regenerate the CI figure baselines (tests/baseline/ci) after an intended change: run the CI profile into a
# fresh temporary outdir, then copy its figure/table data files and PNGs plus versions.json. Review the git
# diff of tests/baseline/ before committing it.
bless: env  # all baselines; ONLY='GLOB ...' (quoted) adds/replaces just the matching files
	@out=$$(mktemp -d); \
	$(BIN)/snakemake --cores $(CORES) --configfile config/ci.yaml --config outdir=$$out/ci -q && \
	$(BIN)/python -m cdprl.figures.baseline bless $$out/ci $(if $(ONLY),--only $(ONLY)) && echo "ran in $$out/ci"

clean:
	rm -rf results .snakemake
