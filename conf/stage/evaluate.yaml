# @package _global_
# `strasnet test stage=evaluate stage.task.methods.ours=CKPT ...`: any set of trained regressors
# (bsup_ks, bsup_soft_ks, ours, or any name) plus the raw k_s, on the test split.
stage:
  name: evaluate
  monitor: null
  mode: min
  task:
    _target_: strasnet.tasks.evaluate.EvaluationTask
    # method name -> checkpoint; null rows are left out (raw_ks is always there). Other names: +stage.task.methods.NAME=CKPT
    methods:
      bsup_ks: null
      bsup_soft_ks: null
      ours: null
    iou_renderer: reference   # reference (VTK, the masks' geometry) | analytic
