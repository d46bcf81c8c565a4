# @package _global_
# `make bench-accuracy`: Table II on a fixed semi-synthetic dataset at 128 x 160, sized for a
# 2-core CPU; seeds (SEED / --seeds) vary the training only. Ablations override a few keys of it:
# conf/experiment/ablation/<name>.yaml, run as `make bench-accuracy EXP=ablation/<name>`.
defaults:
  - override /regressor: efficientnet_lite0  # the same ImageNet trunk for every method
  - override /trainer: cpu
  - override /logger: many

trainer:
  max_epochs: ${protocol.budget}  # a single `strasnet fit experiment=bench_cpu`: the budget
  log_every_n_steps: 20

data:
  image_size: [128, 160]
  batch_size: 16

physical: analytic  # the bottleneck renders with the analytic rho; the learned rho is reported beside it
tolerance: 0.1

protocol:
  description: >-
    The semi-synthetic protocol of the paper's Table II at 128 x 160: 3000 frames of one fixed
    dataset (80 / 10 / 10 train / val / test), psi an EfficientNet-Lite0 with ImageNet weights for
    every method, the analytic renderer in the bottleneck and t = 0.1. Equal compute: BSupK_s and
    BSupSoftK_s train 11 epochs of psi, each on one cosine schedule, each checkpoint chosen by its
    label-free val/select; ours trains 3 epochs with BSupSoftK_s' loss, then 8 of the bottleneck
    from that fit's chosen psi with L_a weighed 1, its checkpoint chosen by loss_r_frozen0 (val L_r
    through phi as it was at epoch 0). The ceiling oracle_k trains until 3 epochs in a row bring
    no new best of its val loss against k (at least 11, at most 33). No test label is seen before
    each seed's final evaluation.
  frames: 3000
  data_seed: 0    # one fixed benchmark dataset for every training seed
  splits: null    # (train, val, test) shares or frame counts; null: the generator's 80 / 10 / 10
  tissue: mucosa  # the procedural backgrounds' family: mucosa (STRAS-like) | serosa (a shifted family)
  # the learned rho: 8192 analytic pairs rendered once, 20 one-cycle epochs in steps of 8 pairs,
  # a 4 x 4 sub-pixel output, each instrument's mask from its own joints, in float32
  physical: [data.train_size=8192, data.fresh=false, data.batch_size=8, trainer.max_epochs=20, stage.task.subpixel=4, stage.task.per_instrument=true, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice, trainer.precision=32]
  inpaint: [trainer.max_epochs=3]
  # overrides shared by every regressor (BSupK_s, BSupSoftK_s, ours, oracle_k); the final evaluation takes none
  regressors: []
  # overrides of ours' fit alone
  ours: [stage.task.alpha_a=1.0, stage.task.select=loss_r_frozen0]
  # equal compute (strasnet.pipeline.budget): every regressor's epochs of psi, ours' warm start
  # (ours_warm epochs with ours_init's loss) counted in them
  budget: 11
  ours_init: bsup_soft_ks  # bsup_ks | bsup_soft_ks; null: ours from the trunk's weights, the whole budget
  ours_warm: 3
  # converge: {max_epochs, patience} (absent here: the budget above) trains BSupK_s, BSupSoftK_s
  # and ours' bottleneck to their own label-free convergence instead, at least the budget
  # (conf/experiment/ablation/converge.yaml; strasnet.pipeline.budget)
  # the ceiling, oracle_k: to the convergence of its val loss against k (a patience rule), at least
  # as long as the longest of the other regressors; one cosine schedule over max_epochs
  ceiling: {max_epochs: 33, patience: 3}
  # overrides of oracle_k's fit alone
  oracle: []
