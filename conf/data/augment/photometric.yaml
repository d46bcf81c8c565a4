# Photometric augmentation of the train split only (strasnet.data.augment.PhotometricAugment):
# nothing moves, so k, k_s and the masks stay true. Every draw is a function of (seed, epoch,
# frame id). Shared by the three regressors of a comparison (they read the same data config).
# Choose: data/augment=photometric; tune single strengths with data.augment.<key>=value.
enabled: true
brightness: 0.2         # gain in [1 - b, 1 + b]
contrast: 0.2           # blend with the mean grey, factor in [1 - c, 1 + c]
saturation: 0.2         # factor in [1 - s, 1 + s]
hue: 0.02               # shift in [-h, h] turns of the colour circle (0.02: 7 deg)
blur_sigma: 1.0         # Gaussian blur std in [0.1, 1] x this [px at data.image_size]
blur_probability: 0.3   # share of frames blurred
noise: 0.02             # Gaussian pixel noise, std in [0, noise] (images in [0, 1])
