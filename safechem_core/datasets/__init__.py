"""Demonstration datasets in robomimic's HDF5 layout (reading, schema check, writing)."""

from __future__ import annotations

from .obs_keys import SourceColumns, parse_source, resolve_obs_keys
from .robomimic import (
    MAX_DEMOS,
    Episode,
    RobomimicDataset,
    check_finite,
    check_robomimic,
    file_sha256,
    read_robomimic,
    write_robomimic,
)

__all__ = [
    "MAX_DEMOS",
    "Episode",
    "RobomimicDataset",
    "SourceColumns",
    "check_finite",
    "check_robomimic",
    "file_sha256",
    "parse_source",
    "read_robomimic",
    "resolve_obs_keys",
    "write_robomimic",
]
