"""What the FSM remembers about each env between steps (`EnvState`), one row per env."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from safechem_core.layout import GRIPPER_OPEN_M

from . import phases as ph

INFER = ph.PHASE_ID["infer"]
#: points of a motion's joint-space path (a polyline through via points, resampled)
PATH_K = 8


@dataclass
class EnvState:
    """The per-env memory of `FsmController`; every array has the batch size as first axis.

    Attributes:
        phase: `(n,)` int, index into `phases.PHASES` (``infer``: not known yet).
        steps_in_phase: `(n,)` control steps since the phase was entered.
        q_from, q_goal: `(n, 7)` joints where the current motion started / ends (rad).
        q_cmd: `(n, 7)` joints commanded this step (rad).
        motion_k, motion_n: `(n,)` steps done / total of the current motion.
        gripper: `(n,)` commanded opening width (m).
        target_pos, target_quat: `(n, 3)`, `(n, 4)` TCP pose of the current waypoint.
        grasp_quat: `(n, 4)` TCP orientation of the planned grasp.
        plan_q: `(n, 3, 7)` joints of the approach, pre-grasp and grasp waypoints.
        plan_pos: `(n, 3, 3)` their TCP positions (m).
        plan_obj: `(n, 3)` object position they were planned for (m).
        plan_ok: `(n,)` the plan holds (False: the next waypoint is solved on its own).
        path: `(n, PATH_K + 1, 7)` joint points of the current motion.
        offset_local: `(n, 3)` object centre in the TCP frame, measured at the grasp (m).
        insert_offset: `(n, 3)` TCP - object (world) when the descent began (m).
        lost: `(n,)` consecutive carrying steps without a grasp.
        retries: `(n,)` retries of this episode.
        speed_scale: `(n,)` factor on every speed (the demonstrator's per-episode tempo).
        reasons: per env, why its state is unrecoverable (None: it is not).
        style: how each env's sequence is executed.
    """

    phase: np.ndarray
    steps_in_phase: np.ndarray
    q_from: np.ndarray
    q_goal: np.ndarray
    q_cmd: np.ndarray
    motion_k: np.ndarray
    motion_n: np.ndarray
    gripper: np.ndarray
    target_pos: np.ndarray
    target_quat: np.ndarray
    grasp_quat: np.ndarray
    plan_q: np.ndarray
    plan_pos: np.ndarray
    plan_obj: np.ndarray
    plan_ok: np.ndarray
    path: np.ndarray
    offset_local: np.ndarray
    insert_offset: np.ndarray
    lost: np.ndarray
    retries: np.ndarray
    speed_scale: np.ndarray
    reasons: list[str | None]
    style: ph.Style

    @classmethod
    def allocate(cls, n: int, style: ph.Style) -> EnvState:
        """`n` envs that know nothing yet (phase ``infer``)."""
        return cls(
            phase=np.full(n, INFER, dtype=np.int64),
            steps_in_phase=np.zeros(n, dtype=np.int64),
            q_from=np.zeros((n, 7)),
            q_goal=np.zeros((n, 7)),
            q_cmd=np.zeros((n, 7)),
            motion_k=np.zeros(n),
            motion_n=np.ones(n),
            gripper=np.full(n, GRIPPER_OPEN_M),
            target_pos=np.zeros((n, 3)),
            target_quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            grasp_quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            plan_q=np.zeros((n, 3, 7)),
            plan_pos=np.zeros((n, 3, 3)),
            plan_obj=np.zeros((n, 3)),
            plan_ok=np.zeros(n, dtype=bool),
            path=np.zeros((n, PATH_K + 1, 7)),
            offset_local=np.zeros((n, 3)),
            insert_offset=np.zeros((n, 3)),
            lost=np.zeros(n, dtype=np.int64),
            retries=np.zeros(n, dtype=np.int64),
            speed_scale=np.ones(n),
            reasons=[None] * n,
            style=style,
        )

    def forget(self, mask: np.ndarray) -> None:
        """Forget the phase, plan, counters and reason of the envs in `mask` `(n,)` bool."""
        self.phase[mask] = INFER
        self.plan_ok[mask] = False
        self.steps_in_phase[mask] = 0
        self.lost[mask] = 0
        self.retries[mask] = 0
        for i in np.flatnonzero(mask).tolist():
            self.reasons[i] = None

    def start_at(
        self, i: int, q: np.ndarray, tcp_pos: np.ndarray, tcp_quat: np.ndarray, gripper: float
    ) -> None:
        """Env `i` stands at joints `q` with the TCP at (`tcp_pos`, `tcp_quat`): no motion."""
        self.q_cmd[i] = q
        self.q_goal[i] = q
        self.q_from[i] = q
        self.path[i] = q
        self.target_pos[i] = tcp_pos
        self.target_quat[i] = tcp_quat
        self.motion_k[i] = self.motion_n[i] = 1.0
        self.gripper[i] = gripper

    def wait(self, i: int) -> None:
        """Env `i` stays where it is commanded now (a motion of no length)."""
        self.q_from[i] = self.q_cmd[i]
        self.q_goal[i] = self.q_cmd[i]
        self.path[i] = self.q_cmd[i]
        self.motion_k[i] = self.motion_n[i] = 1.0


class EnvField:
    """A controller attribute that is the field of the same name of its `EnvState`.

    Keeps ``controller.phase``, ``controller.q_cmd``, ``controller.style`` ... readable and
    assignable while the rows live in ``controller.envs``.
    """

    name: str

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        return getattr(obj.envs, self.name)

    def __set__(self, obj: Any, value: Any) -> None:
        setattr(obj.envs, self.name, value)
