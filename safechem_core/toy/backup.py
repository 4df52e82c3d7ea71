"""The toy backup: the toy expert driven by the privileged state (registered as ``toy``)."""

from __future__ import annotations

import numpy as np

from ..interfaces import BackupController, BackupOutput, TaskState
from ..layout import GOAL_POS, GRIPPER, OBJECT_POS, OBS_DIM, TCP_POS
from ..schemas import EmptyConfig
from ..settings import settings_model
from .task import toy_expert


class ToyBackup(BackupController):
    """The toy task's backup: phases inferred from the state every step (approach, descend,
    grasp, transport); an object knocked out of reach is `unrecoverable` and the arm holds.
    """

    reach_m = (0.3, 0.9)  # x range the toy arm can serve
    robot = "toy"  # the Shield's envelope enforces the toy robot's limits, not the FP3's

    def __init__(self, config: EmptyConfig | None = None) -> None:
        self.config = settings_model(EmptyConfig, config, {}, "ToyBackup")  # no settings
        self._n = 0

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        if n_envs is not None:
            self._n = n_envs

    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        synth = np.zeros((state.n_envs, OBS_DIM))
        synth[:, TCP_POS] = state.tcp_pos
        synth[:, GRIPPER] = state.finger_pos
        synth[:, OBJECT_POS] = state.object_pos
        synth[:, GOAL_POS] = state.goal_pos
        action, phase = toy_expert(synth)
        reasons: list[str | None] = [None] * state.n_envs
        out_of_reach = (state.object_pos[:, 0] < self.reach_m[0]) | (
            state.object_pos[:, 0] > self.reach_m[1]
        )
        for i in np.flatnonzero(out_of_reach):
            action[i, :7] = state.joint_pos[i]
            action[i, 7] = state.finger_pos[i].sum()
            phase[i] = "hold"
            reasons[i] = "object out of reach"
        return BackupOutput(action=action, phase=phase, unrecoverable=reasons)
