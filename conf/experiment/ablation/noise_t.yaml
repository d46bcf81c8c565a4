# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

tolerance: 0.49
tolerance_unit: noise

protocol:
  ablation: 'The tolerance t in units of each joint''s k_s noise sigma: 0.49 sigma.'
