_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
max_epochs: 10
# auto: bf16-mixed (bf16 autocast, float32 master weights) on a CPU with native bf16
# (avx512_bf16 / amx_bf16), else 32-true; a test run: 32-true. Resolved before the Trainer is
# built (src/strasnet/tasks/precision.py); 32 / 32-true / bf16-mixed / 16-mixed are passed as given.
precision: auto
# Not a Trainer argument (the runner takes it out): the convolution weights in channels_last
# when fitting starts. auto: on for a fit on the CPU (float32 too: ~0.7 of the contiguous step,
# docs/networks.md), off on a GPU; true / false.
channels_last: auto
log_every_n_steps: 10
check_val_every_n_epoch: 1
deterministic: false
num_sanity_val_steps: 0
