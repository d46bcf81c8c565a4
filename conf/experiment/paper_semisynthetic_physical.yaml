# @package _global_
# stage=physical at the paper's setting: 100 epochs, batch 64, lr 5e-4 (the stage default), BCE,
# 100k training and 10k test pairs (see paper_semisynthetic.yaml for the scheme). rho depends on
# the robot and the image size only, so this module serves every dataset of that robot.
# The paper's pairs were VTK renders; a fixed pool of 100k at 570 x 760 would hold 87 GB of masks
# in memory, so training pairs are drawn afresh each epoch and rendered by the analytic renderer
# (the same geometry, exact silhouettes); `strasnet test ... data.renderer=reference` scores the
# trained module on VTK renders.
defaults:
  - paper_semisynthetic

trainer:
  max_epochs: 100

data:
  renderer: analytic
  train_size: 100000
  val_size: 2000
  test_size: 10000
  batch_size: 64

stage:
  task:
    # Not in the paper: the widths of the network (the stage default is a CPU size).
    base_channels: 32
    max_channels: 512
