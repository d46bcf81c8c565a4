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
    subpixel: 1        # 1: the paper's full-resolution stack; s: the stack at 1/s, a sub-pixel output
    per_instrument: false  # true: one stack for every instrument, each mask from its own joints
    lr: 5.0e-4         # the peak with lr_schedule=onecycle
    lr_schedule: constant   # constant | onecycle (warm-up to lr, then cosine down; per step)
    loss: bce  # bce | dice | bce+dice
    dice_weight: 1.0   # the Dice term's weight in bce+dice
