# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ablation: 'Photometric augmentation in every regressor''s fit.'
  regressors: [data/augment=photometric]
