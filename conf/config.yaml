# Root configuration of `strasnet fit` / `strasnet test`. One ordered defaults list; the
# `experiment` and `debug` slots stay empty unless chosen on the command line.
defaults:
  - _self_
  - paths: default
  - robot: stras
  - data: semisynthetic
  - stage: ???
  - regressor: resnet50
  - trainer: default
  - logger: tensorboard
  - callbacks: default
  - hydra: default
  - experiment: null
  - debug: null
  - hparams_search: null   # e.g. optuna_tolerance (needs hydra-optuna-sweeper)

task_name: fit
# Soft-MSE tolerance t of L_a, in normalised joint units ([0, 1] over the robot's ranges).
tolerance: 0.1
# range: t as above (the paper's), one value for every joint; noise: t in multiples of each
# joint's noise sigma (robot.joints.noise_sigma), t_j = t * sigma_j / range_j (docs/networks.md).
tolerance_unit: range
seed: 0
# Weight decay of the regressors' optimisers (stage=baseline: psi; stage=bottleneck: psi and phi),
# set here once so that BSupK_s, BSupSoftK_s and ours share it. Adam's L2 term, or with
# decoupled_weight_decay AdamW's decay (p -= lr * weight_decay * p each step; docs/networks.md).
weight_decay: 0.0
decoupled_weight_decay: false
# A checkpoint to test (strasnet test); for strasnet fit, the same as resume=PATH.
ckpt: null
# strasnet fit: continue a fit from a run folder or its checkpoint (PATH), or from this run's
# checkpoints/last.ckpt if there is one (auto; with a fixed hydra.run.dir). PATH also makes the
# run folder that of PATH, so the metric history continues there (docs/reliability.md).
resume: null
# Physical module used where rho is needed: `learned` (PhysicalModuleTask checkpoint) or
# `analytic` (the differentiable soft renderer, no training needed).
physical: analytic
