# @package _global_
# bench_cpu with L_a weighed 1 instead of 2.5 in ours' fit (stage.task.alpha_a), the next step of
# the trend that 10 -> 2.5 measured on the warm start (left t 2.37 -> 2.02 mm in float32,
# reports/bench-accuracy-warm-alpha.md): does a psi that has already fitted k_s gain more on the
# left from leaning further on L_r? Every other stage is bench_cpu's; its seed folders are copies of
# bench-accuracy's with ours fitted again (`--rerun ours`). docs/networks.md, "Ours from BSupSoftK_s".
defaults:
  - bench_cpu

protocol:
  ours: [stage.task.alpha_a=1.0]
