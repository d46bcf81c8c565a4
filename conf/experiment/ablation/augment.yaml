# @package _global_
# bench_cpu with photometric augmentation in every regressor's fit.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  regressors: [data/augment=photometric]
