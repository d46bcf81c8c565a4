# Run and sweep folders: logs/<task>/runs/<time> and logs/<task>/multiruns/<time>/<job num>.
# Microseconds in the name keep two runs started in the same second apart.
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S-%f}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S-%f}
  subdir: ${hydra.job.num}
job:
  chdir: false
job_logging:
  root:
    level: INFO
