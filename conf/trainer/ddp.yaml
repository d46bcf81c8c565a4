# Several GPUs on one node (or several nodes with num_nodes) through Lightning's DDP.
# find_unused_parameters: the bottleneck steps psi and phi in turn (manual optimisation with
# toggled optimisers), so each backward leaves one network without gradients; plain `ddp` stops
# with "parameters that were not used in producing the loss" (checked on 2 CPU processes).
defaults:
  - default
accelerator: gpu
strategy: ddp_find_unused_parameters_true
devices: 4
num_nodes: 1
precision: 16-mixed
sync_batchnorm: true
