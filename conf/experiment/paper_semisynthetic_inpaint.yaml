# @package _global_
# stage=inpaint at the paper's setting: partial-convolution U-Net (Liu et al. 2018: base 64, 7
# levels at this size), VGG-16 perceptual loss with ImageNet weights, batch 12, lr 1e-3, grid
# 6 x 8, trained on background-only frames ("real backgrounds": data.root=DIR takes DIR/
# backgrounds/, data.images=DIR any folder). See paper_semisynthetic.yaml for the scheme.
defaults:
  - paper_semisynthetic

# The paper trained "until visually satisfying": watch val/image_hole_masked_xb in TensorBoard.
trainer:
  max_epochs: 50

data:
  batch_size: 12

stage:
  task:
    base: 64
    depth: 7
    lr: 1.0e-3
    grid: [6, 8]
    # torchvision's vgg16-397923af.pth in the torch hub cache, or a path in perceptual_weights.
    perceptual_backbone: vgg16
    perceptual_weights: imagenet
