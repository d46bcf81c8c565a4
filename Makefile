# The README's two commands, `make demo` and `make test`; each bench-* target is a `strasnet bench ...` (docs/benchmarks.md).
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STRASNET := $(VENV)/bin/strasnet
STAMP := $(VENV)/.installed
export PYVISTA_OFF_SCREEN := true
.PHONY: install demo test test-slow clean bench-accuracy bench-ceiling bench-speed bench-train-step \
  bench-uncertainty bench-criteria bench-mask-leak

install: $(STAMP)  # re-runs only when the project description changes
$(STAMP): pyproject.toml scripts/install-system-deps.sh
	bash scripts/install-system-deps.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)
demo: install
	$(STRASNET) demo outputs/demo
# the default suite on every core (pytest-xdist; one torch thread a test, tests/conftest.py), the
# 25 slowest tests at the end
test: install
	$(PY) -m pytest -q -n auto --dist worksteal --durations=25
test-slow: install
	$(PY) -m pytest -q -m slow

# make bench-accuracy [EXP=ablation/<name>] [SEED=n] [RERUN="ours ..."] [CARRY=REPORT.json] [ALONGSIDE="..."]
# EXP unset: experiment=bench_cpu, reports/bench-accuracy.*; set: outputs/bench-accuracy-<EXP, / as ->/,
# but for the generalisation checks (EXP=generalisation/serosa | generalisation/data_seed_1): reports/.
ACCURACY := bench-accuracy$(if $(EXP),-$(subst /,-,$(EXP)))
ALONG = $(if $(ALONGSIDE),--alongside "$(ALONGSIDE)")
bench-accuracy: install
	$(STRASNET) bench accuracy --experiment $(or $(EXP),bench_cpu) --name $(ACCURACY) --work outputs/$(ACCURACY) \
	  --out $(if $(filter-out generalisation/%,$(EXP)),outputs/$(ACCURACY),reports) $(foreach s,$(or $(SEED),0 1),--seeds $(s)) \
	  $(foreach r,$(RERUN),--rerun $(r)) $(if $(CARRY),--carry $(CARRY)) $(ALONG)

# oracle_k of reports/bench-accuracy.json trained CEILING_EPOCHS epochs (bench_cpu's ceiling: at
# most 33 by its patience rule), every method against it
CEILING_EPOCHS ?= 66
bench-ceiling: install
	$(STRASNET) bench ceiling --report reports/bench-accuracy.json --epochs $(CEILING_EPOCHS) \
	  --work outputs/bench-ceiling --out reports $(ALONG)

# the predict loops run on the CPU benchmark's model at 128 x 160 unless PREDICT_MODEL names another
bench-speed: install  # TRAINED=resnet50=a.pt,efficientnet_lite0=b.pt, PREDICT_MODEL=m.pt: optional
	$(STRASNET) bench speed --out reports $(if $(TRAINED),--trained $(TRAINED)) $(if $(PREDICT_MODEL),--predict-model $(PREDICT_MODEL))

bench-train-step: install
	$(STRASNET) bench train-step --out reports
bench-uncertainty: install
	@test -n "$(MODELS)" -a -n "$(DATA)" || { echo 'usage: make bench-uncertainty MODELS="a.pt [b.pt ...]" DATA=DATASET [SPLIT=test]' >&2; exit 2; }
	$(STRASNET) bench uncertainty $(foreach m,$(MODELS),--models $(m)) --data $(DATA) --split $(or $(SPLIT),test) --out reports

bench-criteria: install
	@test -n "$(RUNS)" || { echo 'usage: make bench-criteria RUNS="run_dir [run_dir ...]" [NAME=criteria-study]' >&2; exit 2; }
	$(STRASNET) bench criteria $(foreach r,$(RUNS),--runs $(r)) --out reports $(if $(NAME),--name $(NAME))

bench-mask-leak: install
	@test -n "$(DATA)" || { echo 'usage: make bench-mask-leak DATA=DATASET [SPLIT=test] [EXPANSIONS="grid sampled ..."] [NAME=mask-leak]' >&2; exit 2; }
	$(STRASNET) bench mask-leak --data $(DATA) --split $(or $(SPLIT),test) $(foreach e,$(EXPANSIONS),--expansions $(e)) \
	  --out reports $(if $(NAME),--name $(NAME))

clean:
	rm -rf outputs logs
