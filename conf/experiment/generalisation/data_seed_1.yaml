# @package _global_
# A generalisation check of bench_cpu (docs/benchmarks.md): its protocol on another dataset;
# protocol.generalisation says which.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  data_seed: 1
  generalisation: 'The same protocol on a second dataset of the same size and kind, generated with data seed 1 instead of 0: no setting of bench_cpu was chosen on it.'
