# @package _global_
# bench_cpu_noise_t with a tolerance of one noise sigma per joint (t = 1, tolerance_unit: noise):
# L_a leaves alone every k_hat within one sigma of k_s (about 68 % of the true k), where t = 0.49
# sigma pulls most frames to within half a sigma of their noisy k_s. It asks whether a wider band
# lets L_r, the image's evidence, decide more of each joint. BSupSoftK_s takes the same t (the
# paper's protocol); BSupK_s, the oracle (t = 0), rho and beta do not change, so its seed folders
# can be copies of bench_cpu_noise_t's with `--rerun bsup_soft_ks ours`. Between the two t, the
# label-free val/loss_r of ours (L_r does not depend on t; docs/results.md, "A sweep") chooses.
defaults:
  - bench_cpu_noise_t

tolerance: 1.0
