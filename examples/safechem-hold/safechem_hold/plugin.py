"""A minimal external plugin: a backup that freezes the arm where it is."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from safechem_core.hookspecs import hookimpl
from safechem_core.interfaces import BackupController, BackupOutput, TaskState
from safechem_core.schemas import StrictModel


class HoldConfig(StrictModel):
    open_gripper: bool = Field(False, description="release the object while holding")


class HoldBackup(BackupController):
    """Holds the current joint positions; keeps (or opens) the gripper."""

    def __init__(self, cfg: HoldConfig | None = None) -> None:
        self.cfg = cfg or HoldConfig()

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass  # stateless: the phase is always "hold"

    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        action = np.zeros((state.n_envs, 8))
        action[:, :7] = state.joint_pos
        action[:, 7] = 0.08 if self.cfg.open_gripper else state.finger_pos.sum(axis=1)
        return BackupOutput(action, ["hold"] * state.n_envs, [None] * state.n_envs)


@hookimpl
def safechem_register(register):
    register(
        kind="backup",
        name="hold",
        factory=HoldBackup,
        config=HoldConfig,
        description="freeze the arm where it is",
    )
