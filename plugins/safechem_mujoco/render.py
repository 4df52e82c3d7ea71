"""Offscreen rendering of one env: EGL, else OSMesa, else a clear `RenderUnavailable`.

The OpenGL context is created here explicitly rather than through ``mujoco.Renderer``, whose
backend is fixed by ``MUJOCO_GL`` when mujoco is first imported (often before this module):
so rendering works headless whatever imported mujoco first. ``MUJOCO_GL=egl`` or ``osmesa``
pins the backend; otherwise EGL is tried, then OSMesa.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from safechem_core.errors import RenderUnavailable, require

_FIX = (
    "Fix: install an OpenGL backend (Debian/Ubuntu: `apt-get install libegl1 libgl1` for EGL "
    "on a GPU or Mesa, or `apt-get install libosmesa6` and set MUJOCO_GL=osmesa)"
)


def _gl_context(width: int, height: int) -> tuple[Any, str]:
    pinned = os.environ.get("MUJOCO_GL", "").lower().strip()
    backends = [pinned] if pinned in ("egl", "osmesa") else ["egl", "osmesa"]
    errors = []
    for name in backends:
        try:
            if name == "egl":
                from mujoco.egl import GLContext
            else:
                from mujoco.osmesa import GLContext
            ctx = GLContext(width, height)
            ctx.make_current()
            return ctx, name
        except Exception as exc:  # missing library, wrong PYOPENGL_PLATFORM, no device ...
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    raise RenderUnavailable(
        "no OpenGL backend could create an offscreen context (" + "; ".join(errors) + "). " + _FIX
    )


class OffscreenRenderer:
    """Renders RGB frames `(height, width, 3)` uint8 of a model's data from a named camera."""

    def __init__(self, model: Any, width: int, height: int) -> None:
        mujoco = require("mujoco", "mujoco")
        self._mj = mujoco
        self.width, self.height = int(width), int(height)
        self._ctx, self.backend = _gl_context(self.width, self.height)
        self._model = model
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._camera = mujoco.MjvCamera()
        self._option = mujoco.MjvOption()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def render(self, data: Any, camera: str) -> np.ndarray:
        """A new frame of `data` seen from the model's camera `camera`."""
        mj = self._mj
        self._ctx.make_current()
        self._camera.type = mj.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = int(self._model.camera(camera).id)
        mj.mjv_updateScene(
            self._model, data, self._option, None, self._camera, mj.mjtCatBit.mjCAT_ALL, self._scene
        )
        mj.mjr_render(self._rect, self._scene, self._con)
        mj.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return np.flipud(self._rgb).copy()  # OpenGL's rows run bottom-up

    def close(self) -> None:
        """Free the GL resources."""
        if self._ctx is not None:
            self._con.free()
            self._ctx.free()
            self._ctx = None


def make_renderer(model: Any, width: int, height: int) -> OffscreenRenderer:
    """An `OffscreenRenderer`, or `RenderUnavailable` saying what to install."""
    offw, offh = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
    if width > offw or height > offh:
        raise RenderUnavailable(
            f"a {width}x{height} frame exceeds the model's offscreen buffer {offw}x{offh}; "
            "Fix: lower render_width / render_height"
        )
    return OffscreenRenderer(model, width, height)


def render_frame(renderer: OffscreenRenderer, data: Any, camera: str) -> np.ndarray:
    """`(H, W, 3)` uint8 RGB frame of `data` seen from `camera`."""
    return renderer.render(data, camera)
