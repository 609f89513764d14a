"""Demonstration data: dataset save/load (Minari format) and converters.

Rollout collection lives in :mod:`drive_il.data.rollout` (imported on its own, not from here).
"""

from drive_il.data.convert import flatten, from_imitation, to_imitation
from drive_il.data.io import (
    FORMAT_VERSION,
    load_dataset,
    package_versions,
    read_metadata,
    save_dataset,
)

__all__ = [
    "FORMAT_VERSION",
    "flatten",
    "from_imitation",
    "load_dataset",
    "package_versions",
    "read_metadata",
    "save_dataset",
    "to_imitation",
]
