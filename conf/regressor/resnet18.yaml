# A lighter trunk for CPU runs.
backbone: resnet18
cut: layer2
weights: null
head_channels: 64
head_hidden: [128, 64]
