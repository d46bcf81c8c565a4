# @package _global_
# `make demo`: the whole pipeline at 64 x 80 on 2 CPU cores in well under 30 minutes.
defaults:
  - override /regressor: resnet18
  - override /trainer: cpu
  - override /logger: many

trainer:
  max_epochs: 8
  log_every_n_steps: 5

data:
  image_size: [64, 80]
  batch_size: 16

physical: analytic
tolerance: 0.1

# Read by the protocol runner (strasnet.pipeline.protocol), not by `strasnet fit`: the dataset
# size, and the overrides of the two frozen stages' runs.
protocol:
  frames: 900
  # (train, val, test) in frames: 300 test frames, enough for the paired bootstrap of `results.md`
  # to tell ours' gaps to the baselines apart; testing them costs seconds
  splits: [540, 60, 300]
  # the learned rho: one-cycle to 3e-3 with bce+dice (docs/studies/learned-rho.md)
  physical: [data.train_size=4096, trainer.max_epochs=6, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice]
  inpaint: []
  # overrides shared by every regressor (BSupK_s, BSupSoftK_s, ours, oracle_k), e.g.
  # [data/augment=photometric, regressor.head_dropout=0.2]; the final evaluation takes none of them
  regressors: []
  # overrides of ours' fit alone: what only the bottleneck has, e.g. [stage.task.expansion=sampled]
  # ours from BSupSoftK_s's chosen psi, L_a weighed 1 in its fit, 8 epochs chosen by
  # loss_r_frozen0: the benchmark's setting (conf/experiment/bench_cpu.yaml;
  # docs/studies/ours-warm-start.md)
  ours: [stage.task.alpha_a=1.0, trainer.max_epochs=8, stage.task.select=loss_r_frozen0]
  # the baseline whose chosen psi ours starts from (bsup_ks | bsup_soft_ks); null: the trunk's weights
  ours_init: bsup_soft_ks
  # overrides of oracle_k's fit alone, e.g. [trainer.max_epochs=10]: the ceiling trained longer than
  # the methods (its checkpoint chosen on val loss against k); []: the regressors' schedule
  oracle: []
