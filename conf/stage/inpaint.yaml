# @package _global_
# The backgroundizer's inpainting network (paper II-B): partial-convolution U-Net trained on
# background-only images with grid-expanded masks of random kinematics as holes.
defaults:
  - override /data: backgrounds

stage:
  name: inpaint
  monitor: val/loss
  mode: min
  task:
    _target_: strasnet.tasks.inpaint.InpaintTask
    base: 32
    depth: 4
    lr: 1.0e-3
    grid: [6, 8]
    expansion: grid  # grid | uncertainty | uncertainty+grid
    # Offline default: EfficientNet-Lite0 with real ImageNet weights (shipped in a PyPI wheel).
    # The paper's VGG-16: perceptual_backbone=vgg16 with its ImageNet file in the torch hub cache
    # (or perceptual_weights=/path/to/vgg16.pth).
    perceptual_backbone: efficientnet_lite0
    perceptual_weights: imagenet
    w_valid: 1.0
    w_hole: 6.0
    w_perceptual: 0.05
    w_style: 0.0
    w_tv: 0.1
