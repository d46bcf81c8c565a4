# @package _global_
# The paper's setting on the phantom dataset (6800 training frames, masks on the 800 test frames):
# the same hyper-parameters as paper_semisynthetic.yaml (read its scheme); reads data=phantom.
defaults:
  - paper_semisynthetic
  - override /data: phantom
