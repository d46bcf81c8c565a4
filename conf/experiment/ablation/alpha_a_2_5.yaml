# @package _global_
# bench_cpu with L_a weighed 2.5 in ours' fit.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ours: [stage.task.alpha_a=2.5, trainer.max_epochs=8, stage.task.select=loss_r_frozen0]
