# @package _global_
# bench_cpu_noise_t with beta's hole cut by the `sampled` expansion (the union of the masks at
# k_s and at 16 draws of k_s + N(0, sigma^2), sigma the robot's noise model) in ours' fit, the
# paper's future work (issue 10, item 6): on the demo data it halves the instrument pixels the grid
# leaves in x_b at about the grid's masked area (docs/networks.md, "The hole beta cuts"). The
# inpainter stays the one trained on grid holes (training it on sampled holes costs 17 renders an
# image); the baselines have no beta and do not change.
defaults:
  - bench_cpu_noise_t

protocol:
  ours: [stage.task.expansion=sampled]
