# @package _global_
# `make bench-accuracy`: the semi-synthetic protocol of Table II at 128 x 160 within 60 minutes per
# seed on a 2-core CPU with native bf16 (24-28 min there, trainer.precision=auto in bf16-mixed; on
# one without, in float32, ours' 8 epochs alone would take ~50 min and a seed about 1.5 h, an
# estimate from the float32 stage times below); experiment=bench_cpu_64x80 keeps the first size for
# comparison. Seeds run one after the other with both cores (two side by side, one core each, ran
# at half speed each: the step is memory-bound). Why these sizes:
# - 128 x 160 images: the tip moves twice as many pixels per mm as at 64 x 80. Measured on 2
#   threads, float32, channels_last, the x_b cache, batch 16 (a 20-batch pilot of every stage):
#   ours ~2.6 s a batch with its validation, each psi-only regressor ~0.45 s, the inpainter ~0.9 s,
#   the physical module ~1.5 s a batch of 64 pairs; generating 3000 frames ~4 min (once).
# - 3000 frames (2400 train / 300 val / 300 test), the 64 x 80 benchmark's dataset size: more
#   distinct images rather than more epochs over few, since every regressor starts to memorise
#   k_s's noise after 2-3 epochs (issue 10's 64 x 80 runs).
# - 3 epochs for the three psi-only regressors (450 batches each), checkpoint by their label-free
#   val/select; ours 8 (below). t = 0.1, the nominal tolerance (a sweep of t does not fit).
# - psi = EfficientNet-Lite0 with its offline ImageNet weights, the stand-in for the paper's
#   ImageNet ResNet-50 (which this machine has no weights for); the same trunk for all methods.
# - Ours starts from BSupSoftK_s's chosen psi (protocol.ours_init), and weighs L_a less than 10 in
#   its fit (protocol.ours; 2.5 first, 1 since, below): that psi has already fitted k_s, so its
#   epochs lean on L_r.
#   Measured as experiment=bench_cpu_warm_alpha before it became this file's default
#   (reports/bench-accuracy-warm-alpha.md, 2 seeds: ours ahead of both baselines on every column of
#   the mean); the cold start (the trunk's weights, alpha_a 10) is experiment=bench_cpu_cold, whose
#   report (reports/bench-accuracy-cold.md) was this benchmark's record until then
#   (docs/networks.md, "Ours from BSupSoftK_s").
# - Ours trains 8 epochs (the demo's count; ~100 s an epoch with native bf16), its checkpoint chosen
#   by loss_r_frozen0 (val L_r through phi as it was at epoch 0's validation: it falls with psi's
#   masks only, where `select` and loss_r also fall with phi's own progress while psi overfits k_s).
#   With 3 or 4 epochs ours' label-free criteria still fell at the last; with 8 chosen by mse_ks
#   (experiment=bench_cpu_ours8_mse, reports/bench-accuracy-ours8-mse.md) ours was better than with
#   3 on every column (than with 4 on all but left IoU), and the criterion study of those runs
#   (reports/criteria-study-ours8.md: rho with the validation IoU +0.96, select's +0.61) chose
#   loss_r_frozen0. The baselines keep val/select (their L_a): no criterion told their 3 epochs apart.
# - Over those eight epochs L_a weighs 1, not 2.5 (experiment=bench_cpu_ours8_alpha1,
#   reports/bench-accuracy-ours8-alpha1.md): the label-free mse_ks at the chosen checkpoint was
#   lower with 1 in both seeds. (With three epochs 1 had been worse by it: bench_cpu_alpha1.) The
#   setting with 2.5 is experiment=bench_cpu_ours8 (reports/bench-accuracy-ours8.md).
defaults:
  - override /regressor: efficientnet_lite0
  - override /trainer: cpu
  - override /logger: many

trainer:
  max_epochs: 3
  log_every_n_steps: 20

data:
  image_size: [128, 160]
  batch_size: 16

physical: analytic
tolerance: 0.1

protocol:
  frames: 3000
  data_seed: 0    # one fixed benchmark dataset; SEED / --seeds vary the training only
  splits: null    # (train, val, test) shares or frame counts; null: the generator's 80 / 10 / 10
  # learned rho, reported beside the analytic renderer the bottleneck uses: one pool of 8192
  # analytic pairs rendered once (~1 min), then 20 epochs of it in one-cycle steps of 8 pairs
  # (20480 steps), its stack at 32 x 40 with a sub-pixel output of 4 x 4 pixels a cell, one stack
  # for both instruments, each mask from its own joints (docs/networks.md, "The learned rho":
  # test IoU 0.971 in both seeds, 10-11 min). The record of 2026-12-17 trained one stack for
  # the whole k, 40 epochs in steps of 32 (test IoU 0.966). In float32 also where
  # trainer.precision=auto picks bf16-mixed (a CPU with native bf16): there this schedule reached
  # 0.9690 / 0.9707 (2026-12-24, seeds 0 / 1) against float32's 0.9710 / 0.9703 on that CPU.
  physical: [data.train_size=8192, data.fresh=false, data.batch_size=8, trainer.max_epochs=20, stage.task.subpixel=4, stage.task.per_instrument=true, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice, trainer.precision=32]
  # 2400 background frames, 3 epochs (450 batches; the 64 x 80 benchmark took 600)
  inpaint: [trainer.max_epochs=3]
  # overrides shared by every regressor (BSupK_s, BSupSoftK_s, ours, oracle_k), e.g.
  # [data/augment=photometric, regressor.head_dropout=0.2]; the final evaluation takes none of them
  regressors: []
  # overrides of ours' fit alone: what only the bottleneck has, e.g. [stage.task.expansion=sampled]
  ours: [stage.task.alpha_a=1.0, trainer.max_epochs=8, stage.task.select=loss_r_frozen0]
  # the baseline whose chosen psi ours starts from (bsup_ks | bsup_soft_ks); null: the trunk's weights
  ours_init: bsup_soft_ks
  # overrides of oracle_k's fit alone, e.g. [trainer.max_epochs=10]: the ceiling trained longer than
  # the methods (its checkpoint chosen on val loss against k); []: the regressors' schedule
  oracle: []
