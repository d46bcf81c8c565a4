# @package _global_
# bench_cpu_noise_t with a tolerance of a quarter noise sigma per joint (t = 0.25, tolerance_unit:
# noise): the other side of bench_cpu_noise_t1 (one sigma) around bench_cpu_noise_t's 0.49, nearer
# BSupK_s's t = 0. BSupSoftK_s takes the same t; its seed folders are copies of bench_cpu_noise_t's
# with `--rerun bsup_soft_ks ours`, and ours' label-free val/loss_r chooses between the t.
# - Its report (reports/bench-accuracy-noise-t025.md, 2026-12-18, AMD EPYC, 2 cores): copies of
#   bench_cpu_noise_t's two seed folders, relabelled, with BSupSoftK_s and ours fitted again.
# - Label-free: ours' val L_r at its chosen epoch is 10.050 / 10.132 (seeds 0 / 1) against 9.917 /
#   10.348 at 0.49: each seed prefers another t, and the test split agrees with it in each (frame
#   by frame, docs/networks.md "Soft MSE L_a"): seed 0 behind on left b and right t, seed 1 ahead
#   on right IoU. 0.25 and 0.49 are not told apart at this scale; the benchmark keeps 0.49.
defaults:
  - bench_cpu_noise_t

tolerance: 0.25
