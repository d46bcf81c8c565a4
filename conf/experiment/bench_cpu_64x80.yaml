# @package _global_
# `make bench-accuracy-64x80`: the benchmark at its first size, kept for comparison with
# experiment=bench_cpu (128 x 160). Table II's semi-synthetic protocol within 60 minutes per seed
# on a 2-core CPU. Why these sizes:
# - 64 x 80 images: a bottleneck batch of 16 (psi + rho + phi + the perceptual loss, both
#   optimiser steps) costs ~0.7 s on two threads in float32 with channels_last and the x_b cache
#   (reports/bench-train-step.md); 128 x 160 costs ~2.4 s, so 10 epochs of 2400 frames would take
#   about an hour for ours alone. This CPU has no native bf16 (emulated bf16 is 1.3-1.6x slower).
# - 3000 frames (2400 train / 300 val / 300 test): more distinct images rather than more epochs
#   over few; the generator makes them in ~2 min.
# - psi = EfficientNet-Lite0 with its offline ImageNet weights, the stand-in for the paper's
#   ImageNet ResNet-50 (which this machine has no weights for); the same trunk for all methods.
# - 10 epochs for all three regressors (1500 batches), checkpoint by the label-free val/select;
#   t = 0.1, the nominal tolerance (a sweep of t does not fit the budget).
defaults:
  - override /regressor: efficientnet_lite0
  - override /trainer: cpu
  - override /logger: many

trainer:
  max_epochs: 10
  log_every_n_steps: 20

data:
  image_size: [64, 80]
  batch_size: 16

physical: analytic
tolerance: 0.1

protocol:
  frames: 3000
  data_seed: 0    # one fixed benchmark dataset; SEED / --seeds vary the training only
  splits: null    # (train, val, test) shares or frame counts; null: the generator's 80 / 10 / 10
  # learned rho, reported beside the analytic renderer the bottleneck uses
  physical: [data.train_size=4096, trainer.max_epochs=8, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice]
  # 2400 background frames; 4 epochs reach the demo's hole loss
  inpaint: [trainer.max_epochs=4]
  # overrides shared by every regressor (BSupK_s, BSupSoftK_s, ours, oracle_k), e.g.
  # [data/augment=photometric, regressor.head_dropout=0.2]; the final evaluation takes none of them
  regressors: []
  # overrides of ours' fit alone: what only the bottleneck has, e.g. [stage.task.expansion=sampled]
  ours: []
  # the baseline whose chosen psi ours starts from (bsup_ks | bsup_soft_ks); null: the trunk's weights
  ours_init: null
  # overrides of oracle_k's fit alone, e.g. [trainer.max_epochs=10]: the ceiling trained longer than
  # the methods (its checkpoint chosen on val loss against k); []: the regressors' schedule
  oracle: []
