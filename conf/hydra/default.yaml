# Run and sweep folders: logs/<task>/runs/<time> and logs/<task>/multiruns/<time>/<job num>.
# Microseconds in the name keep two runs started in the same second apart.
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S-%f}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S-%f}
  subdir: ${hydra.job.num}
job:
  # The job's name: its log file is <run>/train.log (a cv fold job's: cv, by `strasnet cv`).
  name: train
  chdir: false
job_logging:
  root:
    level: INFO
  # The console shows no known-harmless warning and no Lightning INFO line (strasnet --verbose
  # does); the run's log file keeps them (src/strasnet/console.py).
  filters:
    quiet_console:
      "()": strasnet.console.QuietConsole
  handlers:
    console:
      filters: [quiet_console]
# At the end of a multirun (on the launching machine, after every job returned): the summary of
# a fit sweep (sweep.json / sweep.md / sweep.png) and of a cross-validation (cv.json / cv.md /
# cv_iou.png). Each looks at what the jobs wrote and does nothing for other multiruns.
callbacks:
  sweep_summary:
    _target_: strasnet.pipeline.sweep_summary.SweepSummary
  cv_summary:
    _target_: strasnet.pipeline.cv.summary.CVSummary
