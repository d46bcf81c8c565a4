# @package _global_
# The regressor alone on L_a (paper V): tolerance=0 is BSupK_s, the bottleneck's t BSupSoftK_s;
# stage.task.target=k tolerance=0 is oracle_k, psi on the true joints (a ceiling, not a method).
stage:
  name: baseline
  monitor: val/select
  mode: min
  task:
    _target_: strasnet.tasks.baseline.BaselineTask
    regressor: ${regressor}
    tolerance: ${tolerance}
    tolerance_unit: ${tolerance_unit}   # range | noise (conf/config.yaml)
    target: ks                     # ks (the method) | k: the true joints, the oracle_k ceiling (needs k; tolerance=0)
    # a regressor checkpoint (BaselineTask / BottleneckTask) whose psi this fit starts from instead
    # of the trunk's pretrained weights alone, e.g. ours from BSupSoftK_s (protocol.ours_init)
    psi_init: null
    lr: 5.0e-4
    weight_decay: ${weight_decay}  # one value for the three regressors (conf/config.yaml)
    decoupled_weight_decay: ${decoupled_weight_decay}
    lr_schedule: cosine
    grad_clip: 1.0
    # Label-free checkpoint choice (docs/criteria.md): every criterion is logged as
    # val/crit/<name>; `select` names the one logged as val/select, which the checkpoint monitors.
    # select (= loss_a) | loss_a | mse_ks | mae_ks | mask_ks | loss_a_rise | mse_ks_rise
    select: select
    criteria:
      rise_min_delta: 0.0          # <base>_rise: stop at the first epoch not lower by this fraction
# The weights validated, tested and exported: an EMA with warm-up (Lightning's WeightAveraging;
# src/strasnet/tasks/callbacks.py). `callbacks.ema=null` trains without it.
callbacks:
  ema:
    _target_: strasnet.tasks.callbacks.WarmupEMA
    decay: 0.99
