# Background-only images for the inpainting stage. Give `root` (a generated dataset: its
# backgrounds/ folder) or `images` (any folder of instrument-free frames), not both.
_target_: strasnet.data.background_images.BackgroundsDataModule
robot: ${robot}
image_size: [64, 80]
root: ${paths.data_dir}/semisynthetic
images: null
# none | light | heavy (heavy: one image for the whole set, the paper's phantom case)
augment: none
samples_per_epoch: null
val_fraction: 0.1
test_fraction: 0.1
batch_size: 12
num_workers: 0
seed: ${seed}
