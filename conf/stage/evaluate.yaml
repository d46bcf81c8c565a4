# @package _global_
# `strasnet test stage=evaluate stage.task.methods.ours=CKPT ...`: any set of trained regressors
# (bsup_ks, bsup_soft_ks, ours, oracle_k, or any name) plus the raw k_s, on the test split.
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
      oracle_k: null          # psi trained on the true k (stage=baseline stage.task.target=k tolerance=0): the ceiling
    iou_renderer: reference   # reference (VTK, the masks' geometry) | analytic
