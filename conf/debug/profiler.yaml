# @package _global_
trainer:
  profiler: simple
  max_epochs: 1
