# @package _global_
# bench_cpu_noise_t with photometric augmentation of the train split (data/augment=photometric:
# brightness, contrast, saturation, hue, blur, noise; nothing that moves an instrument) for every
# regressor the protocol trains (BSupK_s, BSupSoftK_s, ours, oracle_k), against memorising k_s's
# noise (docs/networks.md, "Against memorising k_s"). Whether it is kept is read from the
# label-free val/select of each regressor, with and without it, never from ground truth: in
# its seed 1 (docs/networks.md, "At the benchmark's scale") every regressor scored worse with it
# at every epoch, so the benchmark keeps data/augment=none.
defaults:
  - bench_cpu_noise_t

protocol:
  regressors: [data/augment=photometric]
