"""Random photometric and geometric augmentation of a background image."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Augmentation:
    """Random photometric and geometric changes of a background image.

    flip:        mirror left-right with probability 1/2 (and up-down with ``vflip``)
    rotation:    maximum rotation [deg] about the image centre (reflected border)
    zoom:        maximum zoom-in: a random crop of 1 / (1 + u * zoom) of each side, u in [0, 1]
    brightness:  gain drawn in [1 - b, 1 + b]
    contrast:    contrast about the mean drawn in [1 - c, 1 + c]
    saturation:  saturation change in [1 - s, 1 + s]
    hue:         maximum hue shift [deg]
    noise:       std of added Gaussian pixel noise (in [0, 1] units)
    """

    flip: bool = True
    vflip: bool = False
    rotation: float = 8.0
    zoom: float = 0.15
    brightness: float = 0.15
    contrast: float = 0.15
    saturation: float = 0.15
    hue: float = 4.0
    noise: float = 0.0

    @classmethod
    def heavy(cls) -> "Augmentation":
        """Strong augmentation for the phantom case (one background image for a whole set)."""
        return cls(
            flip=True, vflip=True, rotation=20.0, zoom=0.35, brightness=0.3,
            contrast=0.25, saturation=0.3, hue=6.0, noise=0.01,
        )

    def __call__(self, rng: np.random.Generator, image: np.ndarray, height: int, width: int) -> np.ndarray:
        """Augment ``image`` (any size, uint8 RGB) and return it at ``height x width``."""
        img = image.astype(np.float32) / 255.0
        ih, iw = img.shape[:2]
        # Geometry: one affine warp (crop + zoom + rotation + flips) straight to the output
        # size, so the image is resampled once.
        cover = max(height / ih, width / iw)
        scale = cover * (1.0 + rng.uniform(0.0, self.zoom))
        angle = rng.uniform(-self.rotation, self.rotation)
        # Room left for the crop centre to move inside the source, in source pixels.
        slack_x = max(0.0, (iw - width / scale) / 2)
        slack_y = max(0.0, (ih - height / scale) / 2)
        cx = iw / 2 + rng.uniform(-slack_x, slack_x) - 0.5
        cy = ih / 2 + rng.uniform(-slack_y, slack_y) - 0.5
        m = cv2.getRotationMatrix2D((cx, cy), angle, scale)
        m[:, 2] += np.array([(width - 1) / 2 - cx, (height - 1) / 2 - cy])
        fx = self.flip and rng.random() < 0.5
        fy = self.vflip and rng.random() < 0.5
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        out = cv2.warpAffine(img, m, (width, height), flags=interp, borderMode=cv2.BORDER_REFLECT_101)
        if fx:
            out = out[:, ::-1]
        if fy:
            out = out[::-1]
        # Colour: hue / saturation in HSV, then contrast and brightness.
        hsv = cv2.cvtColor(np.ascontiguousarray(out), cv2.COLOR_RGB2HSV)
        hsv[..., 0] = (hsv[..., 0] + rng.uniform(-self.hue, self.hue)) % 360.0
        hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(1 - self.saturation, 1 + self.saturation), 0, 1)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
        mean = out.mean()
        out = (out - mean) * rng.uniform(1 - self.contrast, 1 + self.contrast) + mean
        out = out * rng.uniform(1 - self.brightness, 1 + self.brightness)
        if self.noise > 0:
            out = out + rng.normal(0.0, self.noise, out.shape).astype(np.float32)
        return np.clip(np.round(out * 255.0), 0, 255).astype(np.uint8)
