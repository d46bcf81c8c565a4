# @package _global_
# bench_cpu with ours' psi starting from BSupSoftK_s's chosen psi (protocol.ours_init) instead of
# the trunk's ImageNet weights and random heads: the bottleneck as a stage on top of the baseline
# trained on the same L_a (the paper trains psi from ImageNet). No stage costs more time: ours
# trains its 3 epochs as in bench_cpu, from BSupSoftK_s's checkpoint chosen by its label-free
# val/select. The same psi continued for 3 more epochs on L_a alone is the control that says
# whether the gain is the bottleneck's or the extra epochs' (docs/networks.md, "Ours from BSupSoftK_s").
defaults:
  - bench_cpu

protocol:
  ours_init: bsup_soft_ks
