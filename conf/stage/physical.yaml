# @package _global_
# The learned renderer rho (paper II-C): normalised k -> one mask per instrument, BCE.
defaults:
  - override /data: pairs

stage:
  name: physical
  monitor: val/iou
  mode: max
  task:
    _target_: strasnet.tasks.physical.PhysicalModuleTask
    base_channels: 16   # CPU size; the paper-size experiments widen it
    max_channels: 128
    lr: 5.0e-4
    loss: bce  # bce | dice | bce+dice
