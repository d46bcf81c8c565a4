# @package _global_
# bench_cpu_noise_t with beta's hole cut by the `sampled` expansion (the union of the masks at
# k_s and at 16 draws of k_s + N(0, sigma^2), sigma the robot's noise model) in ours' fit, the
# paper's future work (issue 10, item 6): on the demo data it halves the instrument pixels the grid
# leaves in x_b at about the grid's masked area (docs/networks.md, "The hole beta cuts"). The
# inpainter stays the one trained on grid holes (training it on sampled holes costs 17 renders an
# image); the baselines have no beta and do not change.
# - Its report (reports/bench-accuracy-noise-t-sampled.md, 2026-12-18, AMD EPYC, 2 cores): the seed
#   folders are copies of bench_cpu_noise_t's two (every other stage, its settings the same as
#   here, reused as it was trained there) with ours fitted again (`--rerun ours`), 1874 and 1876 s
#   against 1738 and 1656 s with the grid: the union's renders, once per frame per fit.
# - Against the grid, frame by frame on the test split (docs/networks.md): better in seed 1 (left
#   IoU, right t beyond the interval), worse in seed 0 (left t, right IoU): no gain beyond the
#   seed spread, so the benchmark keeps the paper's grid. The label-free val/select cannot make
#   this choice: its L_r is measured on another x_b under each hole.
defaults:
  - bench_cpu_noise_t

protocol:
  ours: [stage.task.expansion=sampled]
