"""The robot: its description (data), rotations and numpy kinematics; no simulator imports.

`load_description()` returns the validated Franka FP3 description every simulator plugin
builds its robot from; `safechem_core.robot.kinematics` computes FK / Jacobian / IK from it.
"""

from __future__ import annotations

from .description import (
    DEFAULT_DESCRIPTION_PATH,
    CollisionPrimitive,
    FingerRecord,
    InertialRecord,
    LinkRecord,
    RobotDescription,
    load_description,
)

__all__ = [
    "DEFAULT_DESCRIPTION_PATH",
    "CollisionPrimitive",
    "FingerRecord",
    "InertialRecord",
    "LinkRecord",
    "RobotDescription",
    "load_description",
]
