# @package _global_
# bench_cpu at 64 x 80, with the schedule of that size: 10 epochs, a shorter rho and inpainter.
defaults: [/experiment/bench_cpu, _self_]

trainer:
  max_epochs: 10

data:
  image_size: [64, 80]

protocol:
  physical: [data.train_size=4096, trainer.max_epochs=8, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice]
  inpaint: [trainer.max_epochs=4]
