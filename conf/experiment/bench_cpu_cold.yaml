# @package _global_
# `make bench-accuracy-cold`: experiment=bench_cpu with ours' psi started from the trunk's ImageNet
# weights and random heads, as the paper trains it, and L_a weighed 10 in its fit: bench_cpu as it
# was until the warm start became its default. Its report (reports/bench-accuracy-cold.md,
# 2026-12-18, an AMD EPYC, each seed alone) was the benchmark's record until then, run as
# `make bench-accuracy`. The record before that one (2026-12-17, a Xeon) is bench_cpu.yaml at commit
# 78504b7: it first trained phi with lr_decoder 1e-4 (the default until the demo-scale colour study
# made it 1e-3), re-ran ours and rho with `--rerun physical ours` and rho twice more with `--rerun
# physical`, and its rho was one stack for the whole k (40 epochs in steps of 32, IoU 0.966).
defaults:
  - bench_cpu

protocol:
  ours: []
  ours_init: null
