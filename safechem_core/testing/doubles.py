"""Reference doubles for tests: a kinematic toy task, a toy ensemble and a toy backup.

They live in `safechem_core.toy` (production registers them, so it must not depend on the kit);
this module re-exports them, with the toy task's constants and helpers, for the kit and for the
tests of plugins: `from safechem_core.testing.doubles import ToyTaskEnv` keeps working.
"""

from __future__ import annotations

from ..toy.backup import ToyBackup
from ..toy.estimator import ToyEstimator
from ..toy.task import (
    CLOSED_BELOW,
    GRASP_RADIUS,
    OPEN_ABOVE,
    TABLE_Z,
    TOY_LIMIT,
    TOY_SCALE,
    TOY_TCP0,
    TOY_VEL,
    ToyTaskEnv,
    toy_expert,
    toy_joints_for,
    toy_tcp,
)

__all__ = [
    "CLOSED_BELOW",
    "GRASP_RADIUS",
    "OPEN_ABOVE",
    "TABLE_Z",
    "TOY_LIMIT",
    "TOY_SCALE",
    "TOY_TCP0",
    "TOY_VEL",
    "ToyBackup",
    "ToyEstimator",
    "ToyTaskEnv",
    "toy_expert",
    "toy_joints_for",
    "toy_tcp",
]
