# @package _global_
# stage=bottleneck for the in-vivo experiment (reads data=invivo): as on the semi-synthetic data.
defaults:
  - paper_semisynthetic_bottleneck
  - override /data: invivo
