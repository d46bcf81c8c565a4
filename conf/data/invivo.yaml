# In-vivo recordings over several days: measured k_s only, masks on each day's test frames.
# Leave-one-day-out cross-validation: data.fold=<day> (e.g. a sweep over the days).
defaults:
  - augment: none        # photometric: train-split augmentation (conf/data/augment/)
  - _self_
_target_: strasnet.data.datamodule.InVivoDataModule
root: ${paths.data_dir}/invivo
batch_size: 8
num_workers: 0
image_size: [64, 80]
fold: null              # a day of frames.csv to hold out; null trains on all days
val_fraction: 0.0
seed: ${seed}           # the training seed: shuffle order and the val_fraction split
pin_memory: false
check_images: true
