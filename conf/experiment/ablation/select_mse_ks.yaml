# @package _global_
# bench_cpu with ours' checkpoint chosen by mse_ks (val MSE of k_hat against k_s).
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ours: [stage.task.alpha_a=1.0, trainer.max_epochs=8, stage.task.select=mse_ks]
