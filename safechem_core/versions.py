"""The SDK's version and those of the engines it can use, read without importing them."""

from __future__ import annotations

import importlib.metadata as md
import platform

_PACKAGES = (
    "numpy",
    "scipy",
    "pydantic",
    "pluggy",
    "h5py",
    "torch",
    "mujoco",
    "pybullet",
    "casadi",
    "gymnasium",
)


def versions() -> dict[str, str | None]:
    """Installed versions (None when absent), read from metadata without importing anything."""
    from . import __version__

    out: dict[str, str | None] = {
        "safechem-shield": __version__,
        "python": platform.python_version(),
    }
    for name in _PACKAGES:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    return out
