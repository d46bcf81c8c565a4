# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ablation: >-
    Every regressor to its own label-free convergence instead of one budget: BSupK_s, BSupSoftK_s
    and ours' bottleneck (after its 3 warm-start epochs) each on one cosine schedule over 30 epochs
    of psi, stopped once 3 epochs in a row bring no new best of its own val/select, never before
    the budget's 11; the ceiling at least as long as the longest of them.
  converge: {max_epochs: 30, patience: 3}
