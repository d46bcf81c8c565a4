# @package _global_
# The kinematic bottleneck (paper II, IV-A): psi and phi trained in alternation; rho, beta frozen.
stage:
  name: bottleneck
  monitor: val/select
  mode: min
  task:
    _target_: strasnet.tasks.bottleneck.BottleneckTask
    regressor: ${regressor}
    tolerance: ${tolerance}
    physical: ${physical}          # analytic | learned
    physical_ckpt: null            # PhysicalModuleTask checkpoint when physical=learned
    inpaint_ckpt: ???              # InpaintTask checkpoint (the backgroundizer)
    rho_sharpness: null            # soft renderer sharpness (null: the renderer's default)
    decoder_base: 16
    decoder_depth: 3
    lr: 5.0e-4                     # psi
    lr_decoder: 1.0e-5             # phi
    alpha_a: 10.0
    alpha_r: 0.001
    perceptual_backbone: efficientnet_lite0   # vgg16 for the paper's loss (needs its weights)
    perceptual_weights: imagenet
    weight_decay: 0.0
    lr_schedule: cosine            # cosine | constant
    grad_clip: 1.0
    ema_decay: 0.99                # 0: no weight average for validation / test / export
