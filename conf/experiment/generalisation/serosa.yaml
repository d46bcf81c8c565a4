# @package _global_
# A generalisation check of bench_cpu (docs/benchmarks.md): its protocol on a dataset whose
# backgrounds are a family the generator's default never makes; protocol.generalisation says which.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  tissue: serosa
  generalisation: 'The same protocol on a dataset of the same size and data seed whose backgrounds are the procedural family serosa (pale fat and serosa, few bluish veins) instead of the default mucosa: no setting of bench_cpu was chosen on it.'
