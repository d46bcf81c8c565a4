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
    tolerance_unit: ${tolerance_unit}   # range | noise (conf/config.yaml)
    physical: ${physical}          # analytic | learned
    physical_ckpt: null            # PhysicalModuleTask checkpoint when physical=learned, read when fitting starts
    inpaint_ckpt: ???              # InpaintTask checkpoint (the backgroundizer), read when fitting starts
    # beta's hole: null keeps the expansion the inpainting checkpoint records; grid | sampled | both
    # | box | box+grid | none cut that one instead (its options, e.g. the draws, stay the checkpoint's)
    expansion: null
    rho_sharpness: null            # soft renderer sharpness (null: the renderer's default)
    decoder_base: 16
    decoder_depth: 3
    # a regressor checkpoint (BaselineTask / BottleneckTask) whose psi this fit starts from instead
    # of the trunk's pretrained weights alone, e.g. ours from BSupSoftK_s (protocol.ours_init)
    psi_init: null
    lr: 5.0e-4                     # psi
    # phi. The paper's 1e-5 is for fits ~100x longer than the CPU ones (docs/networks.md,
    # "Colour of x_hat").
    lr_decoder: 1.0e-3
    alpha_a: 10.0
    # The paper's rule, alpha_a and alpha_r "balance the magnitude of the two losses" (10, 0.001
    # with VGG-16 features), with EfficientNet-Lite0's: L_r starts near 80 and L_a near 0.12 on
    # the demo data, so alpha_r = 10 * 0.12 / 80. The paper configs keep 0.001.
    alpha_r: 0.015
    # the first phi_warmup_steps training batches: psi on alpha_a L_a alone while phi learns L_r
    # (L_r's gradient reaches psi after them); 0: from the first step, as the paper trains
    phi_warmup_steps: 0
    # psi's learning rate rises linearly over the first lr_warmup_steps training batches (1/n of
    # the scheduled rate at the first); 0: the full rate from the first step, as the paper trains
    lr_warmup_steps: 0
    perceptual_backbone: efficientnet_lite0   # vgg16 for the paper's loss (needs its weights)
    perceptual_weights: imagenet
    # + pixel_weight * mean |x_hat - x| in L_r (0: the paper's perceptual loss alone); see
    # docs/networks.md "Colour of x_hat"
    pixel_weight: 0.0
    # the training L_r's per-pixel weight: this share of it is split equally between the
    # instruments of the frame, each over the grid cells its k_s silhouette touches, so that a
    # small instrument counts as much as a large one (src/strasnet/losses/instrument_balance.py);
    # 0: the paper's mean over the image. Validation and the criteria keep the plain mean.
    instrument_balance: 0.0
    weight_decay: ${weight_decay}  # one value for the three regressors (conf/config.yaml)
    decoupled_weight_decay: ${decoupled_weight_decay}
    lr_schedule: cosine            # cosine | constant
    grad_clip: 1.0
    # Label-free checkpoint choice (docs/criteria.md): every criterion is logged as
    # val/crit/<name>; `select` names the one logged as val/select, which the checkpoint monitors.
    # select (alpha_a L_a + alpha_r L_r) | loss_a | mse_ks | mae_ks | mask_ks | loss_a_rise | mse_ks_rise
    # | loss_r | loss_r_frozen<e> | mask_fg | dice_fg
    select: select
    criteria:
      fg_threshold: 0.1            # foreground |x - x_b| > this (mean over RGB in [0, 1])
      frozen_epochs: [0, 1]        # loss_r_frozen<e>: phi frozen at the validation of epoch e
      rise_min_delta: 0.0          # <base>_rise: stop at the first epoch not lower by this fraction
    # beta is frozen: x_b (and its hole mask) of each dataset frame computed once per fit, kept in
    # memory as uint8 | float16 | float32; off: beta at every step. Items a batch marks
    # `augmented` always go through beta (src/strasnet/tasks/background_cache.py).
    xb_cache: uint8
    xb_cache_max_gb: 4.0           # frames beyond it go through beta at every step (570 x 760: 1.7 MB a frame)
# The weights validated, tested and exported: an EMA with warm-up (Lightning's WeightAveraging;
# src/strasnet/tasks/callbacks.py). `callbacks.ema=null` trains without it.
callbacks:
  ema:
    _target_: strasnet.tasks.callbacks.WarmupEMA
    decay: 0.99
