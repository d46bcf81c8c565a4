# @package _global_
# `make demo`: the whole pipeline at 128 x 160 on 2 CPU cores (its time: docs/studies/demo-run.md).
defaults:
  - override /regressor: resnet18
  - override /trainer: cpu
  - override /logger: many

trainer:
  max_epochs: ${protocol.budget}  # a single `strasnet fit experiment=demo`: the budget
  log_every_n_steps: 5

data:
  image_size: [128, 160]
  batch_size: 16

physical: analytic
tolerance: 0.1

# Read by the protocol runner (strasnet.pipeline.protocol), not by `strasnet fit`: the dataset
# size, and the overrides of the two frozen stages' runs.
protocol:
  frames: 1600
  # (train, val, test) in frames: 300 test frames, enough for the paired bootstrap of `results.md`
  # to tell ours' gaps to the baselines apart; testing them costs seconds
  splits: [1200, 100, 300]
  # the learned rho: the benchmark's sub-pixel stack on a pool of 4096 pairs, one-cycle to 3e-3
  # with bce+dice, 4 epochs (docs/studies/learned-rho.md); reported beside the analytic rho that
  # the bottleneck renders with, so its epochs change no regressor's row
  physical: [data.train_size=4096, data.fresh=false, data.batch_size=8, trainer.max_epochs=4, stage.task.subpixel=4, stage.task.per_instrument=true, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice]
  # beta at half the stage's width (base 16, not 32): a quarter of its arithmetic, for the demo's time
  inpaint: [trainer.max_epochs=3, stage.task.base=16]
  # overrides shared by every regressor (BSupK_s, BSupSoftK_s, ours, oracle_k), e.g.
  # [data/augment=photometric, regressor.head_dropout=0.2]; the final evaluation takes none of them
  regressors: []
  # overrides of ours' fit alone: what only the bottleneck has, e.g. [stage.task.expansion=sampled]
  # L_a weighed 1, chosen by loss_r_frozen0: the benchmark's setting (conf/experiment/bench_cpu.yaml;
  # docs/studies/ours-warm-start.md)
  # phi's and psi's warm-ups over the bottleneck's first epoch (75 batches of 16): psi on L_a alone
  # while the fresh phi learns, and a fresh Adam's rate ramped (docs/studies/right-instrument.md)
  # phi at half the stage's width (decoder_base 8, not 16): its forward + backward is about half
  # the bottleneck's step at 16, for the demo's time (docs/studies/demo-run.md)
  ours: [stage.task.alpha_a=1.0, stage.task.select=loss_r_frozen0, stage.task.phi_warmup_steps=75, stage.task.lr_warmup_steps=75, stage.task.decoder_base=8]
  # equal compute (strasnet.pipeline.budget): every regressor's epochs of psi; ours: 3 epochs with
  # BSupSoftK_s' loss, then the rest of the budget of the bottleneck from that fit's chosen psi
  budget: 10
  ours_init: bsup_soft_ks
  ours_warm: 3
  # the ceiling, oracle_k: to the convergence of its val loss against k (a patience rule), at least
  # the budget; one cosine schedule over max_epochs
  ceiling: {max_epochs: 30, patience: 3}
  # overrides of oracle_k's fit alone
  oracle: []
