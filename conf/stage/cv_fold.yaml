# @package _global_
# One fold of leave-one-day-out cross-validation (paper V), run by `strasnet cv`, which sets
# data.fold=<day> for every day of the dataset (src/strasnet/pipeline/cv/). The fold trains the
# inpainting stage, the baselines and the bottleneck on the other days and evaluates them on the
# held-out day; each in a sub-folder of the fold's run folder. Not a LightningModule: `strasnet
# fit stage=cv_fold` has nothing to train.
defaults:
  - override /data: invivo

task_name: cv

stage:
  name: cv_fold
  monitor: null
  mode: min
  # Table III rows to train (raw k_s is always evaluated): bsup_ks (t = 0), bsup_soft_ks, ours.
  methods: [bsup_ks, bsup_soft_ks, ours]
  # Background-only images for the inpainting stage: `auto` = the dataset's backgrounds/ folder
  # without the held-out day's images (by frame id, frames.csv); or a folder, used whole.
  backgrounds: auto
  # physical=learned: a PhysicalModuleTask checkpoint; null trains one in every fold.
  physical_ckpt: null
  # Extra overrides for one stage only, e.g. 'stage.overrides.bottleneck=["stage.task.decoder_base=32"]'.
  overrides:
    physical: []
    inpaint: []
    baseline: []
    bottleneck: []
    evaluate: []
  # errors.png / iou.png / qualitative.png next to every fold's results (strasnet report).
  report: true
