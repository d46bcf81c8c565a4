# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ablation: 'L_a weighed 2.5 in ours'' fit.'
  ours: [stage.task.alpha_a=2.5, stage.task.select=loss_r_frozen0]
