# SLURM through hydra-submitit-launcher: every job of a multirun (a sweep value, an Optuna
# trial, a cross-validation fold) becomes one SLURM job; the summaries (sweep.json, cv.json) are
# written on the submitting machine once all have returned. Needs the plugin, which the base
# install leaves out:
#   pip install hydra-submitit-launcher     (or: pip install -e '.[cluster]')
# Use:
#   strasnet cv experiment=paper_invivo data.root=DIR hydra/launcher=slurm hydra.launcher.partition=gpu
#   strasnet fit -m experiment=paper_semisynthetic_bottleneck tolerance=0.05,0.1 ... hydra/launcher=slurm
# The defaults give one GPU per job. For DDP inside a job (trainer=ddp trainer.devices=4), ask
# for as many tasks as GPUs: hydra.launcher.gpus_per_node=4 hydra.launcher.tasks_per_node=4
# (Lightning finds the SLURM environment itself; every task runs the job, e.g. a whole cv fold,
# and each stage's trainer joins; docs/results.md "Several devices"). The data and logs folders
# must be on a file system the nodes share.
defaults:
  - submitit_slurm

submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 1440          # a paper-size bottleneck run (100 epochs at 570 x 760) takes hours
nodes: 1
gpus_per_node: 1
tasks_per_node: 1
cpus_per_task: 8           # DataLoader workers (data.num_workers in the paper_* experiments)
mem_gb: 64
partition: null
account: null
qos: null
constraint: null
array_parallelism: 16      # folds / trials running at once
max_num_timeout: 2         # requeue a job preempted or out of time (resumes nothing: re-runs it)
signal_delay_s: 120
additional_parameters: {}
setup: null                # e.g. ["source .venv/bin/activate"]
