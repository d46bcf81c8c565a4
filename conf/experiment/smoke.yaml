# @package _global_
# Seconds-long runs of any stage on a tiny dataset (CI and tests): tiny images and networks,
# two epochs. The stages still learn; tests check that their losses fall.
defaults:
  - override /regressor: resnet18
  - override /trainer: cpu
  - override /logger: many

trainer:
  max_epochs: 3
  log_every_n_steps: 1
  # few batches per epoch, whatever the stage's data
  limit_train_batches: 6
  limit_val_batches: 3

data:
  image_size: [32, 40]
  batch_size: 8

physical: analytic
tolerance: 0.1

regressor:
  head_channels: 16
  head_hidden: [32, 16]

# The whole protocol in about a minute (tests of strasnet.pipeline.protocol / bench.accuracy).
protocol:
  description: The whole protocol on 48 frames at the smoke size, for the tests.
  frames: 48
  physical: [data.train_size=64, data.val_size=16, data.test_size=16]
  inpaint: []
  # overrides shared by every regressor (BSupK_s, BSupSoftK_s, ours, oracle_k), e.g.
  # [data/augment=photometric, regressor.head_dropout=0.2]; the final evaluation takes none of them
  regressors: []
  # overrides of ours' fit alone: what only the bottleneck has, e.g. [stage.task.expansion=sampled]
  ours: []
  # every regressor's epochs of psi (strasnet.pipeline.budget): ours from 1 epoch of BSupSoftK_s'
  # loss, then 2 of the bottleneck; the ceiling until 1 epoch brings no new best, 3 to 5 epochs
  budget: 3
  ours_init: bsup_soft_ks
  ours_warm: 1
  ceiling: {max_epochs: 5, patience: 1}
