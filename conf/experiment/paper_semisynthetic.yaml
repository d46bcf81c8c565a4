# @package _global_
# The paper's training setting (Sestini et al., RA-L 2021, IV-A; docs/results.md), for GPU users:
# 570 x 760 images, psi = ResNet-50 cut after layer2 with ImageNet weights, batch 36, 100 epochs,
# Adam (lr 5e-4 psi, 1e-5 phi and alpha 10 / 0.001 are the stage defaults, conf/stage/*.yaml).
#
# How the paper_* files fit together. A task or DataModule rejects arguments it does not know,
# so an experiment may only set keys that every stage it is used with accepts. This file sets
# only such keys (trainer, image size, batch, the regressor group) and is the whole setting of
# stage=baseline and stage=evaluate; what one stage alone takes lives in
# paper_<dataset>_<stage>.yaml (physical, inpaint, bottleneck), which starts from this file:
#   strasnet fit  stage=physical   experiment=paper_semisynthetic_physical
#   strasnet fit  stage=inpaint    experiment=paper_semisynthetic_inpaint data.root=DIR
#   strasnet fit  stage=baseline   experiment=paper_semisynthetic data.root=DIR tolerance=0   # BSupK_s
#   strasnet fit  stage=bottleneck experiment=paper_semisynthetic_bottleneck data.root=DIR \
#                 stage.task.inpaint_ckpt=CKPT stage.task.physical_ckpt=CKPT
#   strasnet test stage=evaluate   experiment=paper_semisynthetic data.root=DIR stage.task.methods.ours=CKPT ...
# `strasnet cv experiment=paper_invivo ...` takes paper_invivo_<stage> for each stage by itself.
# Data: this file reads data=semisynthetic (the default); paper_phantom, paper_invivo and their
# _bottleneck files choose data=phantom / invivo; the _physical and _inpaint files keep the
# stage's own (pairs, backgrounds), which is why they start from this file, not a dataset's.
# Not in the paper, kept from the project's defaults: the cosine learning-rate schedule and the
# weight average (EMA) of psi used for validation; stage.task.lr_schedule=constant
# callbacks.ema=null gives the paper's text literally.
defaults:
  - override /trainer: gpu
  - override /regressor: resnet50

trainer:
  max_epochs: 100
  log_every_n_steps: 50

data:
  image_size: [570, 760]
  batch_size: 36
  num_workers: 8

regressor:
  cut: layer2
  # torchvision's ImageNet file from the torch hub cache ($TORCH_HOME/hub/checkpoints/
  # resnet50-0676ba61.pth) or a path; nothing is downloaded, a missing file stops with a message.
  weights: imagenet

# The paper tuned t by a hyper-parameter search and does not give the value: sweep it
# (`strasnet fit -m ... tolerance=0.02,0.05,0.1` or hparams_search=optuna_tolerance).
tolerance: 0.1
# The paper's rho is the learned physical module (paper_*_physical trains it).
physical: learned
