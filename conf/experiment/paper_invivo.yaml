# @package _global_
# The paper's setting on the in-vivo dataset (28800 frames over 4 days, masks on 400 frames a
# day), evaluated by leave-one-day-out cross-validation:
#   strasnet cv experiment=paper_invivo data.root=DIR [hydra/launcher=slurm]
# Same hyper-parameters as paper_semisynthetic.yaml (read its scheme); reads data=invivo.
defaults:
  - paper_semisynthetic
  - override /data: invivo
