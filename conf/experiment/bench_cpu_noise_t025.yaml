# @package _global_
# bench_cpu_noise_t with a tolerance of a quarter noise sigma per joint (t = 0.25, tolerance_unit:
# noise): the other side of bench_cpu_noise_t1 (one sigma) around bench_cpu_noise_t's 0.49, nearer
# BSupK_s's t = 0. BSupSoftK_s takes the same t; its seed folders are copies of bench_cpu_noise_t's
# with `--rerun bsup_soft_ks ours`, and ours' label-free val/loss_r chooses between the t.
defaults:
  - bench_cpu_noise_t

tolerance: 0.25
