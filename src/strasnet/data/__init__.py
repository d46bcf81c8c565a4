"""Datasets on disk and what serves them to training.

The format (``format``, specified for users in ``docs/dataset-format.md``) and its checker
(``validate``) are re-exported here. The rest is imported from its module: the semi-synthetic
generator (``generate``, ``backgrounds``, ``preview``) and the Lightning DataModules
(``datamodule``: frames of a dataset; ``background_images``: instrument-free images for the
inpainting stage; ``pairs``: (k, mask) pairs for the physical module), which this package
leaves out so that reading or checking a dataset does not import Lightning.
"""

from strasnet.data.format.files import resolve_inside
from strasnet.data.format.meta import make_meta
from strasnet.data.format.reader import Dataset, read_dataset
from strasnet.data.format.schema import (
    FORMAT_VERSION,
    SPLITS,
    DatasetError,
    FrameRecord,
    Problem,
    frame_columns,
    k_columns,
    ks_columns,
    mask_columns,
)
from strasnet.data.format.writer import DatasetWriter
from strasnet.data.validate import check_data_report, validate_dataset

__all__ = [
    "FORMAT_VERSION",
    "SPLITS",
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "FrameRecord",
    "Problem",
    "check_data_report",
    "frame_columns",
    "k_columns",
    "ks_columns",
    "make_meta",
    "mask_columns",
    "read_dataset",
    "resolve_inside",
    "validate_dataset",
]
