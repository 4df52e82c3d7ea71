"""Demonstration datasets in robomimic's HDF5 layout (reading, schema check, writing)."""

from __future__ import annotations

from .env_meta import ROBOMIMIC_ENV_TYPES, ROBOMIMIC_GYM_TYPE, gym_env_id, robomimic_env_meta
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
    "ROBOMIMIC_ENV_TYPES",
    "ROBOMIMIC_GYM_TYPE",
    "Episode",
    "RobomimicDataset",
    "SourceColumns",
    "check_finite",
    "check_robomimic",
    "file_sha256",
    "gym_env_id",
    "parse_source",
    "read_robomimic",
    "resolve_obs_keys",
    "robomimic_env_meta",
    "write_robomimic",
]
