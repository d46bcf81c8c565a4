# @package _global_
# stage=bottleneck at the paper's setting: psi and phi in alternation, Adam lr 5e-4 / 1e-5,
# alpha_a 10, alpha_r 0.001, batch 36, 100 epochs, VGG-16 perceptual L_r with ImageNet weights,
# the learned rho (stage.task.physical_ckpt=CKPT of paper_*_physical; physical=analytic for the
# soft renderer instead). See paper_semisynthetic.yaml for the scheme.
defaults:
  - paper_semisynthetic

stage:
  task:
    lr: 5.0e-4
    lr_decoder: 1.0e-5
    alpha_a: 10.0
    alpha_r: 0.001
    perceptual_backbone: vgg16
    perceptual_weights: imagenet
    # Not in the paper: the UU-net's widths and depth (a 18 x 24 bottom map at 570 x 760).
    decoder_base: 16
    decoder_depth: 5
