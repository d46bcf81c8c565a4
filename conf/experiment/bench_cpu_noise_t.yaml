# @package _global_
# `make bench-accuracy-noise-t`: experiment=bench_cpu_cold (128 x 160, the same dataset, stages and
# epochs, ours from the trunk's weights) with the tolerance in multiples of each joint's noise
# sigma, to compare with the benchmark's record of then (reports/bench-accuracy-cold.md, t = 0.1 of
# the range):
# - t = 0.49 sigma (tolerance_unit: noise) is t = 0.1 of the range on the three left joints
#   (sigma is 0.21 of their ranges) and 0.041 / 0.070 / 0.052 on the right ones, whose noise is
#   0.083 / 0.14 / 0.11 of their ranges: with t = 0.1 there, L_a ignored most of right t's error
#   (a band of 4.8 mm against a 4 mm sigma; docs/networks.md, "Soft MSE L_a"). BSupK_s and the
#   oracle (t = 0) do not change; BSupSoftK_s takes the same t as ours.
# - rho in one-cycle steps of 16 pairs for 30 epochs of its pool (15360 steps), the ten-minute
#   choice of docs/networks.md ("Steps of 16"), where bench_cpu runs steps of 32 for 40 epochs;
#   the bottleneck does not use rho (physical=analytic).
# - On the AMD EPYC its first seed ran on (2 cores, no AVX-512) the bottleneck's 3 epochs took
#   29 min and the seed 72 min, over the 60 minutes bench_cpu was sized for on the Xeon of its
#   report (there: 19 and 56 min).
defaults:
  - bench_cpu_cold

tolerance: 0.49
tolerance_unit: noise

protocol:
  physical: [data.train_size=8192, data.fresh=false, data.batch_size=16, trainer.max_epochs=30, stage.task.subpixel=4, stage.task.lr_schedule=onecycle, stage.task.lr=3e-3, stage.task.loss=bce+dice]
