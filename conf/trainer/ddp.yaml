# Several GPUs on one node (or several nodes with num_nodes) through Lightning's DDP.
# find_unused_parameters: the frozen stages inside the bottleneck (beta, a learned rho, the
# perceptual network) take part in the forward but get no gradient, and a skipped (non-finite)
# step runs no backward at all; plain `ddp` can stop with "parameters that were not used in
# producing the loss".
defaults:
  - default
accelerator: gpu
strategy: ddp_find_unused_parameters_true
devices: 4
num_nodes: 1
precision: 16-mixed
sync_batchnorm: true
