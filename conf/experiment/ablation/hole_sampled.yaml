# @package _global_
# bench_cpu with beta's sampled hole (masks at draws of the k_s noise model) in ours' fit.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ours: [stage.task.alpha_a=1.0, trainer.max_epochs=8, stage.task.select=loss_r_frozen0, stage.task.expansion=sampled]
