# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ablation: 'Ours'' psi from the trunk''s weights, with the stage''s own L_a weight and schedule.'
  ours: []
  ours_init: null  # the whole budget of the bottleneck
  ours_warm: 0
