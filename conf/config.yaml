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
seed: 0
# A checkpoint to test (strasnet test) or to resume from (strasnet fit).
ckpt: null
# Physical module used where rho is needed: `learned` (PhysicalModuleTask checkpoint) or
# `analytic` (the differentiable soft renderer, no training needed).
physical: analytic
