"""Instrument-free endoscope backgrounds: procedural mucosa, or the images of a folder.

The semi-synthetic generator composites rendered instruments onto these, and the inpainting
stage (backgroundizer beta) trains on them. :func:`procedural_background` (``procedural.py``, its
layers in ``layers.py``) imitates real STRAS frames from a seeded ``numpy.random.Generator``
alone, so a dataset is reproducible from its seed. :class:`BackgroundSource` (``source.py``)
serves either procedural images or the images of a user's folder (``files.py``: real background
frames), optionally augmented (``augment.py``), which is the phantom case of the paper: one
background image, strongly augmented.

Every image is numpy uint8 RGB (H, W, 3). Every public name is re-exported here.
"""

from strasnet.data.backgrounds.augment import Augmentation
from strasnet.data.backgrounds.files import (
    IMAGE_SUFFIXES,
    BackgroundError,
    fit_to_size,
    list_background_images,
    read_rgb,
)
from strasnet.data.backgrounds.procedural import DEFAULT_TISSUE, TISSUES, endoscope_border, procedural_background
from strasnet.data.backgrounds.source import BackgroundSource

__all__ = [
    "DEFAULT_TISSUE",
    "IMAGE_SUFFIXES",
    "TISSUES",
    "Augmentation",
    "BackgroundError",
    "BackgroundSource",
    "endoscope_border",
    "fit_to_size",
    "list_background_images",
    "procedural_background",
    "read_rgb",
]
