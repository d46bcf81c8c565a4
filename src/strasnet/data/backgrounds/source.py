"""The source of a dataset's backgrounds: procedural images, or the images of a folder."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from strasnet.data.backgrounds.augment import Augmentation
from strasnet.data.backgrounds.files import BackgroundError, fit_to_size, list_background_images, read_rgb
from strasnet.data.backgrounds.procedural import DEFAULT_TISSUE, TISSUES, procedural_background

# Decoded folder images kept in memory (a folder of real frames may hold thousands).
_CACHE_SIZE = 64


class BackgroundSource:
    """Backgrounds of one size: procedural ones, or the images of a folder.

    With ``folder=None`` every call of :meth:`sample` draws a new procedural image of the family
    ``tissue`` (``procedural.TISSUES``: ``mucosa``, the default, or ``serosa``). With a
    folder, every image file in it (sorted by name) is a candidate; :meth:`sample` picks one
    uniformly with ``rng``, fits it to the size (cover and centre crop), and applies
    ``augmentation`` if given (``Augmentation.heavy()`` for the one-image phantom case). The
    folder is checked when the source is made: a folder with no image file, or a file that
    OpenCV cannot decode, raises :class:`BackgroundError` naming it.
    """

    def __init__(
        self,
        height: int,
        width: int,
        folder: str | Path | None = None,
        augmentation: Augmentation | None = None,
        tissue: str = DEFAULT_TISSUE,
    ) -> None:
        if tissue not in TISSUES:
            raise BackgroundError(f"tissue {tissue!r}: choose one of {', '.join(TISSUES)}")
        if folder is not None and tissue != DEFAULT_TISSUE:
            raise BackgroundError(f"tissue {tissue!r} is a family of procedural backgrounds; a folder ({folder}) "
                                  "brings its own images: give one or the other")
        self.height, self.width = int(height), int(width)
        self.tissue = tissue
        self.folder = None if folder is None else Path(folder)
        self.augmentation = augmentation
        self.files: list[Path] = []
        self._cache: dict[int, np.ndarray] = {}
        if self.folder is not None:
            self.files = list_background_images(self.folder)
            for f in self.files:
                if not cv2.haveImageReader(str(f)):
                    raise BackgroundError(f"background image {f}: not a format OpenCV can read")
            # Decode the first one now, so a broken folder fails before any work is done.
            self._load(0)

    @property
    def procedural(self) -> bool:
        return self.folder is None

    def __len__(self) -> int:
        return len(self.files)

    def describe(self) -> str:
        """Provenance for a dataset's metadata."""
        what = ("procedural" if self.tissue == DEFAULT_TISSUE else f"procedural {self.tissue}") if self.folder is None \
            else str(self.folder)
        if self.augmentation is not None:
            what += f", augmented {self.augmentation}"
        return what

    def _load(self, i: int) -> np.ndarray:
        """Image ``i`` decoded (and fitted, when not augmented), kept for the next draws."""
        if i not in self._cache:
            if len(self._cache) >= _CACHE_SIZE:
                self._cache.pop(next(iter(self._cache)))
            img = read_rgb(self.files[i])
            if self.augmentation is None:
                img = fit_to_size(img, self.height, self.width)
            img.setflags(write=False)
            self._cache[i] = img
        return self._cache[i]

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One background, uint8 RGB (height, width, 3), drawn from ``rng``."""
        if self.folder is None:
            img = procedural_background(rng, self.height, self.width, self.tissue)
            if self.augmentation is not None:
                img = self.augmentation(rng, img, self.height, self.width)
            return img
        img = self._load(int(rng.integers(len(self.files))))
        if self.augmentation is not None:
            return self.augmentation(rng, img, self.height, self.width)
        return img.copy()
