# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ablation: 'Ours'' checkpoint chosen by mse_ks (val MSE of k_hat against k_s).'
  ours: [stage.task.alpha_a=1.0, stage.task.select=mse_ks]
