"""`safechem-shield version`: the SDK's version and those of the engines it can use."""

from __future__ import annotations

import argparse
import importlib.metadata as md
import json
import platform
from typing import Any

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
    from .. import __version__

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


def add_parser(sub: Any) -> None:
    p = sub.add_parser("version", help="print the SDK and dependency versions")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    v = versions()
    if args.json:
        print(json.dumps(v, indent=2))
    else:
        for k, val in v.items():
            print(f"{k:16s} {val or '(not installed)'}")
    return 0
