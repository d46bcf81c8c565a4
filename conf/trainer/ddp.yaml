# Several GPUs on one node (or several nodes with num_nodes) through Lightning's DDP.
defaults:
  - default
accelerator: gpu
strategy: ddp
devices: 4
num_nodes: 1
precision: 16-mixed
sync_batchnorm: true
