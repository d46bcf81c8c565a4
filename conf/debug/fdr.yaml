# @package _global_
# One batch of train and val through everything (fast_dev_run).
trainer:
  fast_dev_run: true
  accelerator: cpu
logger: null
