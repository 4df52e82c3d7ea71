"""Frames of one env with PyBullet's TinyRenderer (CPU only: no GPU, no OpenGL context).

The viewpoints are the core's `safechem_core.tasks.scenery.CAMERAS`, the same as MuJoCo's.
"""

from __future__ import annotations

import numpy as np

from safechem_core.errors import RenderUnavailable, require
from safechem_core.tasks.scenery import CAMERA_FOVY_DEG, CAMERAS

__all__ = ["render_frame"]


def render_frame(client_id: int, camera: str, width: int, height: int) -> np.ndarray:
    """`(height, width, 3)` uint8 RGB frame of the client's scene seen from `camera`."""
    p = require("pybullet", "pybullet")
    eye, target = CAMERAS[camera]
    view = p.computeViewMatrix(list(eye), list(target), [0.0, 0.0, 1.0], physicsClientId=client_id)
    proj = p.computeProjectionMatrixFOV(
        CAMERA_FOVY_DEG, width / height, 0.02, 6.0, physicsClientId=client_id
    )
    try:
        _, _, rgba, _, _ = p.getCameraImage(
            width,
            height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=client_id,
        )
    except p.error as exc:
        raise RenderUnavailable(
            f"PyBullet's TinyRenderer failed ({exc}). Fix: check that the env is not closed"
        ) from exc
    frame = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
    return np.ascontiguousarray(frame)
