tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  # Pinned: each run folder holds exactly one version, so sweeps never collide.
  version: ""
  default_hp_metric: false
