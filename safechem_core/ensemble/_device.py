"""Choosing the torch device from a config string."""

from __future__ import annotations

import torch

from ..errors import ConfigError


def resolve_device(device: str) -> torch.device:
    """'auto' -> CUDA when available, else CPU; a `ConfigError` for CUDA without a GPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(
            f"device={device!r} but torch sees no CUDA device. Fix: use device='auto' or 'cpu'."
        )
    return torch.device(device)
