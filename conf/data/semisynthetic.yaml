# Semi-synthetic dataset (rendered instruments on real backgrounds, ground truth k known).
# Written by `strasnet generate`; format in docs/dataset-format.md.
defaults:
  - augment: none        # photometric: train-split augmentation (conf/data/augment/)
  - _self_
_target_: strasnet.data.datamodule.SemiSyntheticDataModule
root: ${paths.data_dir}/semisynthetic
batch_size: 8
num_workers: 0          # raise on a workstation; 0 keeps tests and 2-core machines simple
image_size: [64, 80]    # [H, W] of the batches (CPU size; the paper uses [570, 760])
val_fraction: 0.0       # fraction of train frames moved to validation (if there is no val split)
seed: ${seed}           # the training seed: shuffle order and the val_fraction split
pin_memory: false
check_images: true      # decode every image and mask in setup (see `strasnet check-data`)
