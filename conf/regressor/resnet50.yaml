# The paper's psi: ResNet-50 cut after layer2 (docs/networks.md), one head per instrument.
backbone: resnet50
cut: layer2
# null: random initialisation (nothing is downloaded here); imagenet: torchvision's file in the
# torch hub cache (a clear error says where when it is missing); or a path to that file.
weights: null
head_channels: 128
head_hidden: [256, 64]
# Dropout before each linear layer of the heads, in training only (0: none); against
# memorising k_s. The same regressor group serves BSupK_s, BSupSoftK_s and ours.
head_dropout: 0.0
