# A lighter trunk for CPU runs.
backbone: resnet18
cut: layer2
weights: null
head_channels: 64
head_hidden: [128, 64]
# Dropout before each linear layer of the heads, in training only (0: none); against
# memorising k_s. The same regressor group serves BSupK_s, BSupSoftK_s and ours.
head_dropout: 0.0
