# strasnet: the two README commands are `make demo` and `make test`.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STRASNET := $(VENV)/bin/strasnet
STAMP := $(VENV)/.installed
export PYVISTA_OFF_SCREEN := true

.PHONY: install demo test test-slow clean

install: $(STAMP)

# Idempotent: re-runs only when the project description changes.
$(STAMP): pyproject.toml scripts/install-system-deps.sh
	bash scripts/install-system-deps.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: install
	$(STRASNET) demo outputs/demo

test: install
	$(PY) -m pytest -q

test-slow: install
	$(PY) -m pytest -q -m slow

# Inference speed of psi and the renderers (CPU, and CUDA when present): reports/bench-speed.{json,md};
# with a model file (default: the demo's bottleneck, when `make demo` has run) its trained psi per backend and
# the whole predict loop too.
PREDICT_MODEL ?= $(wildcard outputs/demo/runs/ours/model.pt)
.PHONY: bench-speed
bench-speed: install
	$(PY) -m strasnet.bench.speed --out reports $(if $(PREDICT_MODEL),--predict-model $(PREDICT_MODEL) --models $(PREDICT_MODEL))

# The bottleneck's training step, batch 16 at 64 x 80 and 128 x 160 on 2 threads: float32, channels_last,
# bf16-mixed, each with beta at every step and with the x_b cache, and its parts per network:
# reports/bench-train-step.{json,md} (about 10 minutes on 2 idle cores; run it alone).
.PHONY: bench-train-step
bench-train-step: install
	$(PY) -m strasnet.bench.speed_train --out reports

# Table II on a fixed-seed semi-synthetic benchmark at 128 x 160 (experiment=bench_cpu): seeds 0
# and 1 one after the other, under an hour each on 2 cores; `SEED=n` runs that seed alone. The
# report (reports/bench-accuracy.{json,md}) holds every finished seed under outputs/bench-accuracy.
# bench-accuracy-64x80 is the same at the first size (experiment=bench_cpu_64x80), for comparison.
# The options, for each of these targets:
#   SEED=n                   that seed alone (default: 0 1)
#   RERUN="physical ours"    fit only those stages again in the finished seed folders
#   CARRY=reports/<name>.json   add that report's seeds that the work folder lacks (seeds run in
#                            other sessions), e.g. `make bench-accuracy-noise-t SEED=1 CARRY=reports/bench-accuracy-noise-t.json`
#   ALONGSIDE="..."          what else ran on the machine meanwhile, said in the report
# bench-accuracy-noise-t: bench_cpu with the tolerance in multiples of each joint's noise sigma
# (experiment=bench_cpu_noise_t, reports/bench-accuracy-noise-t.{json,md}).
# bench-accuracy-noise-t-sampled: bench_cpu_noise_t with beta's sampled hole in ours' fit
# (experiment=bench_cpu_noise_t_sampled; its report re-ran ours alone in copies of
# bench-accuracy-noise-t's seed folders: docs/networks.md, "The hole beta cuts").
# bench-accuracy-noise-t1 / -t025: bench_cpu_noise_t with a tolerance of one / a quarter noise
# sigma (experiment=bench_cpu_noise_t1 / _t025; their reports re-ran BSupSoftK_s and ours in
# copies of those folders: docs/networks.md, "Soft MSE L_a").
# bench-accuracy-cold: bench_cpu with ours' psi from the trunk's weights and L_a weighed 10, as the
# paper trains it (experiment=bench_cpu_cold; the record until ours' warm start became bench_cpu's default).
# bench-accuracy-warm: bench_cpu_cold with ours' psi starting from BSupSoftK_s's chosen psi
# (experiment=bench_cpu_warm; docs/networks.md, "Ours from BSupSoftK_s").
# bench-accuracy-warm-alpha: bench_cpu_warm with L_a's weight in ours' fit 2.5 instead of 10
# (experiment=bench_cpu_warm_alpha, which bench_cpu now is; docs/networks.md, "Ours from BSupSoftK_s").
# bench-accuracy-alpha1: bench_cpu with L_a weighed 1 in ours' fit (experiment=bench_cpu_alpha1; its report
# re-ran ours in copies of bench-accuracy's seed folders: docs/networks.md, "Ours from BSupSoftK_s").
# bench-accuracy-ours4: bench_cpu with a fourth epoch in ours' fit (experiment=bench_cpu_ours4; its report
# likewise re-ran ours in copies of bench-accuracy's seed folders).
# bench-accuracy-ours8-mse: ours' eight epochs chosen by mse_ks (experiment=bench_cpu_ours8_mse; its
# report likewise re-ran ours in copies of bench-accuracy's seed folders).
# bench-accuracy-ours8: ours' eight epochs chosen by loss_r_frozen0 with L_a weighed 2.5
# (experiment=bench_cpu_ours8; bench_cpu's setting from 05:14 to 06:26 on 2026-12-24, its report
# `make bench-accuracy RERUN=ours` then).
# bench-accuracy-ours8-alpha1: that with L_a weighed 1, bench_cpu's setting since
# (experiment=bench_cpu_ours8_alpha1; its report re-ran ours in copies of bench-accuracy's seed folders).
BENCH_OPTS = --seeds $(or $(SEED),0 1) --out reports $(if $(RERUN),--rerun $(RERUN)) \
  $(if $(CARRY),--carry $(CARRY)) $(if $(ALONGSIDE),--alongside "$(ALONGSIDE)")
# every variant runs experiment=bench_cpu_<its suffix, - read as _> into outputs/<target>
BENCH_VARIANTS = bench-accuracy-64x80 bench-accuracy-cold bench-accuracy-noise-t bench-accuracy-noise-t-sampled \
  bench-accuracy-noise-t1 bench-accuracy-noise-t025 bench-accuracy-warm bench-accuracy-warm-alpha \
  bench-accuracy-alpha1 bench-accuracy-ours4 bench-accuracy-ours8-mse \
  bench-accuracy-ours8 bench-accuracy-ours8-alpha1
.PHONY: bench-accuracy $(BENCH_VARIANTS)
bench-accuracy: install
	$(PY) -m strasnet.bench.accuracy $(BENCH_OPTS) --work outputs/bench-accuracy
$(BENCH_VARIANTS): bench-accuracy-%: install
	$(PY) -m strasnet.bench.accuracy $(BENCH_OPTS) --experiment bench_cpu_$(subst -,_,$*) \
	  --name $@ --work outputs/$@

# The ceiling trained longer: oracle_k of reports/bench-accuracy.json fitted CEILING_EPOCHS (10) epochs on
# that report's dataset and training seeds, tested on its test frames, every method of the report
# measured against it: reports/bench-ceiling.{json,md} (about 15 min a seed on 2 cores at 128 x 160).
CEILING_EPOCHS ?= 10
.PHONY: bench-ceiling
bench-ceiling: install
	$(PY) -m strasnet.bench.ceiling --report reports/bench-accuracy.json --epochs $(CEILING_EPOCHS) \
	  --work outputs/bench-ceiling --out reports $(if $(ALONGSIDE),--alongside "$(ALONGSIDE)")

# Uncertainty scores (ensemble std, TTA std, fit score) against the true per-frame error on a
# dataset with ground-truth k: reports/bench-uncertainty.{json,md}.
#   make bench-uncertainty MODELS="seed0/model.pt seed1/model.pt" DATA=outputs/bench-accuracy/data
# A model file written with `strasnet export CKPT OUT.pt --with-decoder` adds the fit score.
.PHONY: bench-uncertainty
bench-uncertainty: install
	@test -n "$(MODELS)" -a -n "$(DATA)" || { echo 'usage: make bench-uncertainty MODELS="a.pt [b.pt ...]" DATA=DATASET [SPLIT=test]' >&2; exit 2; }
	$(PY) -m strasnet.bench.uncertainty --models $(MODELS) --data $(DATA) --split $(or $(SPLIT),test) --out reports

# The label-free checkpoint criteria against the validation ground truth, per epoch, over fits'
# CSV logs (docs/criteria.md): reports/criteria-study.{json,md}, or reports/<NAME>.{json,md} with NAME=.
#   make bench-criteria RUNS="outputs/demo/runs outputs/bench-accuracy/seed0/runs/ours"
# A path is a run folder (csv/metrics.csv) or a folder of them.
.PHONY: bench-criteria
bench-criteria: install
	@test -n "$(RUNS)" || { echo 'usage: make bench-criteria RUNS="run_dir [run_dir ...]"' >&2; exit 2; }
	$(PY) -m strasnet.bench.criteria --runs $(RUNS) --out reports $(if $(NAME),--name $(NAME))

# How much of the true instruments each of beta's hole-mask expansions leaves outside the hole, and
# how much of the image it masks, on a dataset's split: reports/mask-leak.{json,md}.
#   make bench-mask-leak DATA=outputs/demo/data [SPLIT=test] [EXPANSIONS="grid sampled both box:t=1sigma"]
#   [NAME=mask-leak-bench]: reports/<NAME>.{json,md}, another dataset's report beside the demo's
.PHONY: bench-mask-leak
bench-mask-leak: install
	@test -n "$(DATA)" || { echo 'usage: make bench-mask-leak DATA=DATASET [SPLIT=test] [EXPANSIONS="grid sampled ..."] [NAME=mask-leak]' >&2; exit 2; }
	$(PY) -m strasnet.bench.mask_leak --data $(DATA) --split $(or $(SPLIT),test) $(if $(EXPANSIONS),--expansions $(EXPANSIONS)) --out reports $(if $(NAME),--name $(NAME))

clean:
	rm -rf outputs logs
