# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ablation: 'Beta''s sampled hole (masks at draws of the k_s noise model) in ours'' fit.'
  ours: [stage.task.alpha_a=1.0, stage.task.select=loss_r_frozen0, stage.task.expansion=sampled]
