# @package _global_
# stage=inpaint for the phantom ("phantom backgrounds"): a single background-only image of the
# phantom, strongly augmented (rotation, crop, lighting ...): data.root=DIR with the one image in
# DIR/backgrounds/, or data.images=FOLDER.
defaults:
  - paper_semisynthetic_inpaint

data:
  augment: heavy
  # One picture: an epoch of this many augmented draws (the size of the real backgrounds set).
  samples_per_epoch: 6000
