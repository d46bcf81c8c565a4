# @package _global_
trainer:
  overfit_batches: 2
  max_epochs: 30
  accelerator: cpu
