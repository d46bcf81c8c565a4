# @package _global_
# stage=inpaint for the in-vivo experiment: the "real backgrounds" (instrument-free in-vivo
# frames; in `strasnet cv`, those of the training days).
defaults:
  - paper_semisynthetic_inpaint
