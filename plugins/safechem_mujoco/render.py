"""Offscreen rendering of one env (EGL, else OSMesa), with a clear error where neither works.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it is first imported; importing
`safechem_mujoco.env` first sets ``MUJOCO_GL=egl`` on a headless machine unless the variable
is already set (use ``MUJOCO_GL=osmesa`` for software rendering).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from safechem_core.errors import RenderUnavailable, require

_FIX = (
    "Fix: install an OpenGL backend (Debian/Ubuntu: `apt-get install libegl1 libgl1` for EGL, "
    "or `libosmesa6` and set MUJOCO_GL=osmesa before importing mujoco)"
)


def make_renderer(model: Any, width: int, height: int) -> Any:
    """A `mujoco.Renderer` for `model`, or `RenderUnavailable` saying what to install."""
    mujoco = require("mujoco", "mujoco")
    backend = os.environ.get("MUJOCO_GL", "(unset)")
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # GL failures surface as several exception types
        raise RenderUnavailable(
            f"no OpenGL context could be created for offscreen rendering (MUJOCO_GL={backend}: "
            f"{type(exc).__name__}: {exc}). {_FIX}"
        ) from exc


def render_frame(renderer: Any, data: Any, camera: str) -> np.ndarray:
    """`(H, W, 3)` uint8 RGB frame of `data` seen from `camera`."""
    renderer.update_scene(data, camera=camera)
    frame = renderer.render()
    return np.ascontiguousarray(frame, dtype=np.uint8)
