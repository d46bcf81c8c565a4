# @package _global_
# An ablation of bench_cpu (docs/benchmarks.md): protocol.ablation says what it changes.
defaults: [/experiment/bench_cpu, _self_]

data:
  image_size: [64, 80]

protocol:
  ablation: 'The 64 x 80 size, with the schedule of that size: a budget of 10 epochs, a shorter rho and inpainter.'
  budget: 10
  physical: [data.train_size=4096, trainer.max_epochs=8, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice]
  inpaint: [trainer.max_epochs=4]
