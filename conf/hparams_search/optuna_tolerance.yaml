# @package _global_
# Optuna search of the soft-MSE tolerance t (the paper tuned t by a hyper-parameter search).
# Needs the Hydra Optuna sweeper, which the base install leaves out:
#   pip install hydra-optuna-sweeper        (or: pip install -e '.[cluster]')
# Then, e.g.:
#   strasnet fit hparams_search=optuna_tolerance stage=bottleneck data.root=DIR \
#       stage.task.inpaint_ckpt=CKPT [hydra.sweeper.n_trials=20] [hydra/launcher=slurm]
# Each trial is a fit run in logs/fit/multiruns/<time>/<trial>/; the value Optuna minimises is
# what `strasnet fit` returns, the label-free val/select of the run's best checkpoint (no labels
# are used). sweep.json / sweep.md in the multirun folder list every trial with its ground-truth
# validation metrics beside it. Note that val/select contains L_a(t), which falls as t grows;
# the sweep summary also ranks the trials by the t-independent reconstruction loss val/loss_r.
defaults:
  - override /hydra/sweeper: optuna

hydra:
  mode: MULTIRUN
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    direction: minimize
    study_name: tolerance
    storage: null          # e.g. sqlite:///logs/optuna.db to resume a study
    n_trials: 12
    n_jobs: 1
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 4
    params:
      # normalised units (fraction of each joint's range); sweep.md shows mm / deg
      tolerance: tag(log, interval(0.005, 0.3))
