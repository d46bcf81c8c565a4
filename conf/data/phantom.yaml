# Phantom recordings: measured k_s only, masks on the test frames (IoU).
defaults:
  - augment: none        # photometric: train-split augmentation (conf/data/augment/)
  - _self_
_target_: strasnet.data.datamodule.PhantomDataModule
root: ${paths.data_dir}/phantom
batch_size: 8
num_workers: 0
image_size: [64, 80]
val_fraction: 0.0
seed: ${seed}           # the training seed: shuffle order and the val_fraction split
pin_memory: false
check_images: true
