# @package _global_
# bench_cpu with L_a weighed 2.5 in ours' eight epochs (chosen by loss_r_frozen0): bench_cpu's
# setting from 2026-12-24 05:14 until L_a weighed 1 over the same eight epochs
# (experiment=bench_cpu_ours8_alpha1) replaced it; its report (reports/bench-accuracy-ours8.md) was
# `make bench-accuracy RERUN=ours` then, ours fitted again in the record's seed folders.
defaults:
  - bench_cpu

protocol:
  ours: [stage.task.alpha_a=2.5, trainer.max_epochs=8, stage.task.select=loss_r_frozen0]
