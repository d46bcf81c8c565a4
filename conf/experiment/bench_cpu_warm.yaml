# @package _global_
# bench_cpu with L_a weighed 10 in ours' fit, as in bench_cpu_cold: ours' psi starts from
# BSupSoftK_s's chosen psi (protocol.ours_init) instead of the trunk's ImageNet weights and random
# heads, the bottleneck as a stage on top of the baseline trained on the same L_a (the paper trains
# psi from ImageNet). No stage costs more time: ours trains its 3 epochs as in bench_cpu_cold, from
# BSupSoftK_s's checkpoint chosen by its label-free val/select. The same psi continued for 3 more
# epochs on L_a alone is the control that says whether the gain is the bottleneck's or the extra
# epochs' (docs/networks.md, "Ours from BSupSoftK_s").
# - Its report (reports/bench-accuracy-warm.md, 2026-12-18, AMD EPYC, both seeds alone): the right
#   instrument ahead of both baselines beyond the interval on every column in both seeds, the left
#   behind the cold start (left t +0.2 to +0.3 mm); ours' val/select does not tell the two starts
#   apart (0.5060 against 0.5041 cold in seed 0, 0.5065 against 0.5126 in seed 1), so bench_cpu
#   kept the cold start until bench_cpu_warm_alpha (L_a weighed 2.5) was measured. The control
#   (BSupSoftK_s continued 3 epochs from the same psi) is behind this ours on every column in both seeds.
defaults:
  - bench_cpu

protocol:
  ours: []
  ours_init: bsup_soft_ks
