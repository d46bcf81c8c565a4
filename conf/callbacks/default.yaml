model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "best-{epoch:03d}"
  monitor: ${stage.monitor}
  mode: ${stage.mode}
  save_top_k: 1
  auto_insert_metric_name: false
# The latest state, every epoch (Lightning's save_last only follows new bests).
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
rich_progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
rich_model_summary:
  _target_: lightning.pytorch.callbacks.RichModelSummary
  max_depth: 1
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
