# @package _global_
# The backgroundizer's inpainting network (paper II-B): partial-convolution U-Net trained on
# background-only images with expanded masks of random kinematics as holes.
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
    # How m_s (rendered at k_s) grows into the hole beta inpaints (strasnet.models.backgroundizer):
    #   grid      the paper's: every grid cell m_s touches
    #   sampled   union of the masks at k_s and at uncertainty_samples draws of k_s + N(0, noise_sigma^2)
    #   both      sampled, then the grid
    #   box       union of the masks at a lattice (box_levels per joint) of the box k_s +- box_tolerance
    #   box+grid  box, then the grid
    #   none      m_s itself (no expansion)
    # `make bench-mask-leak DATA=...` measures each one's leak and area (docs/networks.md).
    expansion: grid
    uncertainty_samples: 16
    box_tolerance: ${tolerance}   # normalised joint units, a scalar or one per joint
    box_tolerance_unit: ${tolerance_unit}   # noise: a scalar box_tolerance in multiples of each joint's sigma
    box_levels: 2                 # 2: the corners; 3: corners, edge midpoints and centre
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
