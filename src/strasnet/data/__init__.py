"""Datasets on disk: the format (``format``), its checker (``validate``) and the Lightning
DataModules (``datamodule``, imported lazily because it pulls in Lightning).

The format is specified for users in ``docs/dataset-format.md``.
"""

from strasnet.data.format import (
    FORMAT_VERSION,
    SPLITS,
    Dataset,
    DatasetError,
    DatasetWriter,
    FrameRecord,
    Problem,
    frame_columns,
    k_columns,
    ks_columns,
    make_meta,
    mask_columns,
    read_dataset,
    resolve_inside,
)
from strasnet.data.validate import check_data_report, validate_dataset

_LAZY = {
    "StrasDataModule",
    "SemiSyntheticDataModule",
    "PhantomDataModule",
    "InVivoDataModule",
    "FrameDataset",
}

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
    *sorted(_LAZY),
]


def __getattr__(name: str):
    if name in _LAZY:
        from strasnet.data import datamodule

        return getattr(datamodule, name)
    raise AttributeError(f"module 'strasnet.data' has no attribute {name!r}")
