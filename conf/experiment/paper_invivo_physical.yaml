# @package _global_
# stage=physical for the in-vivo experiment: rho does not depend on the dataset.
defaults:
  - paper_semisynthetic_physical
