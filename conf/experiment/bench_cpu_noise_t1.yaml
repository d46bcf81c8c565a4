# @package _global_
# bench_cpu_noise_t with a tolerance of one noise sigma per joint (t = 1, tolerance_unit: noise):
# L_a leaves alone every k_hat within one sigma of k_s (about 68 % of the true k), where t = 0.49
# sigma pulls most frames to within half a sigma of their noisy k_s. It asks whether a wider band
# lets L_r, the image's evidence, decide more of each joint. BSupSoftK_s takes the same t (the
# paper's protocol); BSupK_s, the oracle (t = 0), rho and beta do not change, so its seed folders
# can be copies of bench_cpu_noise_t's with `--rerun bsup_soft_ks ours`. Between the two t, the
# label-free val/loss_r of ours (L_r does not depend on t; docs/results.md, "A sweep") chooses.
# - Its report (reports/bench-accuracy-noise-t1.md, 2026-12-18, AMD EPYC, 2 cores): copies of
#   bench_cpu_noise_t's two seed folders, relabelled, with BSupSoftK_s and ours fitted again.
# - Label-free: ours' val L_r at its chosen epoch is higher with one sigma in both seeds (9.977 /
#   10.407 against 9.917 / 10.348 with 0.49), so the criterion keeps 0.49.
# - The test split agrees (frame by frame, docs/networks.md "Soft MSE L_a"): one sigma is behind
#   beyond the interval on 3 of ours' 8 columns in seed 0 (right t, r, IoU) and 2 in seed 1 (left
#   b, IoU), ahead on one (seed 1's right t); BSupSoftK_s loses more. The benchmark keeps 0.49.
defaults:
  - bench_cpu_noise_t

tolerance: 1.0
