"""The on-disk dataset format: its vocabulary, files, metadata, rows, reader and writer.

A dataset is a folder (specified for users in ``docs/dataset-format.md``)::

    meta.yaml      name, source, image_size [H, W], robot (inline), joints {order, units},
                   format_version
    frames.csv     one row per frame: frame, image, day, split, ks_<joint>..., [k_<joint>...],
                   [mask_<instrument>...]
    images/*.png   RGB
    masks/*.png    single channel, 0 / 255

Modules: ``schema`` (file names, columns, :class:`FrameRecord`, :class:`Problem`,
:class:`DatasetError`), ``files`` (:func:`resolve_inside`, the single gate every path in
``frames.csv`` passes, and PNG encoding), ``meta`` (``meta.yaml``), ``rows`` (the cells of one
``frames.csv`` row), ``reader`` (:class:`Dataset`, :func:`read_dataset`) and ``writer``
(:class:`DatasetWriter`). Every public name is re-exported here.
"""

from strasnet.data.format.files import (
    UnsafePathError,
    decode_png,
    encode_png,
    read_image,
    read_mask,
    resolve_inside,
)
from strasnet.data.format.meta import load_meta, make_meta, parse_image_size
from strasnet.data.format.reader import Dataset, load_frames, read_dataset
from strasnet.data.format.rows import ParsedRow, RowFacts
from strasnet.data.format.schema import (
    BACKGROUNDS_DIR,
    BASE_COLUMNS,
    FORMAT_VERSION,
    FRAMES_FILE,
    IMAGES_DIR,
    MASKS_DIR,
    META_FILE,
    META_KEYS,
    PNG_COMPRESSION,
    PNG_MAGIC,
    SPLITS,
    DatasetError,
    FrameRecord,
    Problem,
    frame_columns,
    instruments_of_joints,
    k_columns,
    ks_columns,
    mask_columns,
)
from strasnet.data.format.writer import DatasetWriter

__all__ = [
    "BACKGROUNDS_DIR",
    "BASE_COLUMNS",
    "FORMAT_VERSION",
    "FRAMES_FILE",
    "IMAGES_DIR",
    "MASKS_DIR",
    "META_FILE",
    "META_KEYS",
    "PNG_COMPRESSION",
    "PNG_MAGIC",
    "SPLITS",
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "FrameRecord",
    "ParsedRow",
    "Problem",
    "RowFacts",
    "UnsafePathError",
    "decode_png",
    "encode_png",
    "frame_columns",
    "instruments_of_joints",
    "k_columns",
    "ks_columns",
    "load_frames",
    "load_meta",
    "make_meta",
    "mask_columns",
    "parse_image_size",
    "read_dataset",
    "read_image",
    "read_mask",
    "resolve_inside",
]
