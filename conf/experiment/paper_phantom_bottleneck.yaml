# @package _global_
# stage=bottleneck for the phantom experiment (reads data=phantom): as on the semi-synthetic data.
defaults:
  - paper_semisynthetic_bottleneck
  - override /data: phantom
