# Pairs (k, m) for the physical module: k uniform in the robot's ranges, m rendered.
_target_: strasnet.data.pairs.KinematicPairsDataModule
robot: ${robot}
image_size: [64, 80]
# analytic: the soft renderer at high sharpness, fresh pairs every epoch (unless fresh: false);
# reference: the VTK renderer, a fixed pool rendered once (cached in cache_dir).
renderer: analytic
# false: one pool of train_size analytic pairs rendered before the first epoch (and cached) instead
# of train_size new pairs rendered every epoch; the reference renderer always uses a pool
fresh: true
train_size: 4096
val_size: 256
test_size: 512
batch_size: 64
num_workers: 0
seed: ${seed}
cache_dir: ${paths.data_dir}/cache
