# @package _global_
# stage=physical for the phantom experiment: rho does not depend on the dataset.
defaults:
  - paper_semisynthetic_physical
