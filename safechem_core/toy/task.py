"""The toy task: a kinematic pick-and-carry world, its robot and a scripted expert.

The toy robot is NOT the FP3: its first three "joints" are Cartesian TCP axes (0.2 m per rad)
so the task logic stays obvious. Registered as the simulator ``toy``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from ..errors import SimulationError
from ..interfaces import TaskEnv, TaskState
from ..layout import (
    ACTION_DIM,
    CONTROL_DT_S,
    GOAL_POS,
    GRIPPER,
    GRIPPER_OPEN_M,
    JOINT_POS,
    OBJECT_POS,
    OBS_DIM,
    TCP_POS,
)
from ..schemas import SimulatorConfig
from ..settings import settings_model

TOY_TCP0 = np.array([0.5, 0.0, 0.3])  # TCP at q = 0 (m)
TOY_SCALE = 0.2  # m of TCP travel per rad of joints 1-3
TOY_LIMIT = 2.5  # rad, every toy joint
TOY_VEL = 2.0  # rad/s, every toy joint
TABLE_Z = 0.02  # object centre height when resting on the table (m)
GRASP_RADIUS = 0.02  # m
CLOSED_BELOW = 0.03  # gripper width that holds the toy object (m)
OPEN_ABOVE = 0.05  # gripper width that lets it go (m)
TOY_MAX_STEPS = 200  # the toy task's own episode length (control steps)


class ToyTaskConfig(SimulatorConfig):
    """Settings of the ``toy`` simulator: `SimulatorConfig`'s, with the task named ``toy``
    unless told otherwise (the toy world is one task whatever its name)."""

    task: str = Field("toy", description="task name (the toy world is the same for any)")


def toy_tcp(q: np.ndarray) -> np.ndarray:
    """`(n, 7)` joints -> `(n, 3)` TCP position of the toy robot."""
    return TOY_TCP0 + TOY_SCALE * q[:, :3]


def toy_joints_for(tcp: np.ndarray) -> np.ndarray:
    """Inverse of `toy_tcp` (joints 4-7 at zero), clipped to the toy limits."""
    q = np.zeros((tcp.shape[0], 7))
    q[:, :3] = (tcp - TOY_TCP0) / TOY_SCALE
    return np.clip(q, -TOY_LIMIT, TOY_LIMIT)


def toy_expert(obs: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """A stateless scripted policy for the toy task: `(n, 29)` obs -> `(n, 8)` action, phases."""
    tcp, obj, goal = obs[:, TCP_POS], obs[:, OBJECT_POS], obs[:, GOAL_POS]
    width = obs[:, GRIPPER].sum(axis=1)
    near = np.linalg.norm(tcp - obj, axis=1) < GRASP_RADIUS
    holding = near & (width < CLOSED_BELOW)
    above = np.linalg.norm((tcp - obj)[:, :2], axis=1) < 0.01
    target = obj + np.array([0.0, 0.0, 0.1])
    grip = np.full(obs.shape[0], GRIPPER_OPEN_M)
    phase = np.full(obs.shape[0], "approach", dtype=object)
    descend = above & ~near
    target[descend] = obj[descend]
    phase[descend] = "descend"
    grasp = near & ~holding
    target[grasp] = obj[grasp]
    grip[grasp] = 0.0
    phase[grasp] = "grasp"
    target[holding] = goal[holding]
    grip[holding] = 0.0
    phase[holding] = "transport"
    action = np.zeros((obs.shape[0], ACTION_DIM))
    action[:, :7] = toy_joints_for(target)
    action[:, 7] = grip
    return action, [str(p) for p in phase]


class ToyTaskEnv(TaskEnv):
    """A kinematic pick-and-carry task: grasp the object, carry it within 2 cm of the goal.

    Joints move toward their targets at `TOY_VEL`; the object follows the TCP while grasped;
    opening the gripper with the object in the air is a ``"drop"``. Success is held 3 steps.
    """

    simulator = "toy"
    seeds_per_env = True

    def __init__(self, config: ToyTaskConfig | None = None, **fields: Any) -> None:
        """Args: `config` (`ToyTaskConfig`: task, n_envs, seed, max_episode_steps, None: the
        task's own 200), or its fields by name, e.g. ``ToyTaskEnv(n_envs=3, seed=0)``."""
        self.config: ToyTaskConfig = settings_model(ToyTaskConfig, config, fields, "ToyTaskEnv")
        n_envs = self.config.n_envs
        self.n_envs = n_envs
        self.task = self.config.task
        self.max_steps = self.config.max_episode_steps or TOY_MAX_STEPS
        self._seed_seq = np.random.SeedSequence(self.config.seed)
        self._rngs = [np.random.default_rng(s) for s in self._seed_seq.spawn(n_envs)]
        self._q = np.zeros((n_envs, 7))
        self._qd = np.zeros((n_envs, 7))
        self._width = np.full(n_envs, GRIPPER_OPEN_M)
        self._obj = np.zeros((n_envs, 3))
        self._goal = np.zeros((n_envs, 3))
        self._grasped = np.zeros(n_envs, dtype=bool)
        self._step = np.zeros(n_envs, dtype=np.int64)
        self._held = np.zeros(n_envs, dtype=np.int64)

    @property
    def action_low(self) -> np.ndarray:
        return np.r_[np.full(7, -TOY_LIMIT), 0.0]

    @property
    def action_high(self) -> np.ndarray:
        return np.r_[np.full(7, TOY_LIMIT), GRIPPER_OPEN_M]

    def reset(
        self, seed: int | np.ndarray | None = None, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        idx = np.arange(self.n_envs) if mask is None else np.flatnonzero(mask)
        if seed is not None and np.ndim(seed) == 1:  # one seed per env (`seeds_per_env`)
            for i in idx:
                ss = np.random.SeedSequence(int(np.asarray(seed)[i]), spawn_key=(0,))
                self._rngs[i] = np.random.default_rng(ss)
        elif seed is not None:
            children = np.random.SeedSequence(seed).spawn(self.n_envs)
            for i in idx:
                self._rngs[i] = np.random.default_rng(children[i])
        for i in idx:
            rng = self._rngs[i]
            self._obj[i] = [rng.uniform(0.4, 0.6), rng.uniform(-0.1, 0.1), TABLE_Z]
            self._goal[i] = [rng.uniform(0.4, 0.6), rng.uniform(-0.1, 0.1), 0.15]
        self._q[idx] = 0.0
        self._qd[idx] = 0.0
        self._width[idx] = GRIPPER_OPEN_M
        self._grasped[idx] = False
        self._step[idx] = 0
        self._held[idx] = 0
        return self._obs(), {}

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.n_envs, ACTION_DIM):
            raise SimulationError(
                f"action has shape {a.shape}, expected ({self.n_envs}, {ACTION_DIM}): 7 joint "
                "targets (rad) + gripper width (m) per env"
            )
        if not np.all(np.isfinite(a)):
            raise SimulationError("action contains NaN or inf; send finite joint targets")
        a = np.clip(a, self.action_low, self.action_high)
        max_dq = TOY_VEL * CONTROL_DT_S
        q_new = self._q + np.clip(a[:, :7] - self._q, -max_dq, max_dq)
        self._qd = (q_new - self._q) / CONTROL_DT_S
        self._q = q_new
        self._width = a[:, 7].copy()
        tcp = toy_tcp(self._q)
        near = np.linalg.norm(tcp - self._obj, axis=1) < GRASP_RADIUS
        self._grasped |= near & (self._width < CLOSED_BELOW)
        released = self._grasped & (self._width > OPEN_ABOVE)
        drop = released & (self._obj[:, 2] > TABLE_Z + 0.01)
        self._grasped &= ~released
        self._obj[self._grasped] = tcp[self._grasped]
        self._obj[drop, 2] = TABLE_Z  # it falls onto the table
        at_goal = self._grasped & (np.linalg.norm(self._obj - self._goal, axis=1) < 0.02)
        self._held = np.where(at_goal, self._held + 1, 0)
        success = self._held >= 3
        self._step += 1
        truncated = (self._step >= self.max_steps) & ~success & ~drop
        kinds: list[str | None] = ["drop" if d else None for d in drop]
        info = {"success": success, "safety_violation": drop.copy(), "violation_kind": kinds}
        return self._obs(), success.astype(np.float64), success | drop, truncated, info

    def _obs(self) -> np.ndarray:
        obs = np.zeros((self.n_envs, OBS_DIM))
        obs[:, TCP_POS] = toy_tcp(self._q)
        obs[:, 3] = 1.0  # identity quaternion (w, x, y, z)
        obs[:, GRIPPER] = self._width[:, None] / 2.0
        obs[:, JOINT_POS] = self._q
        obs[:, JOINT_POS.stop : JOINT_POS.stop + 7] = self._qd
        obs[:, OBJECT_POS] = self._obj
        obs[:, GOAL_POS] = self._goal
        return obs

    def task_state(self) -> TaskState:
        n = self.n_envs
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        return TaskState(
            joint_pos=self._q.copy(),
            joint_vel=self._qd.copy(),
            finger_pos=np.repeat(self._width[:, None] / 2.0, 2, axis=1),
            tcp_pos=toy_tcp(self._q),
            tcp_quat=quat,
            object_pos=self._obj.copy(),
            object_quat=quat.copy(),
            object_linvel=np.zeros((n, 3)),
            object_angvel=np.zeros((n, 3)),
            goal_pos=self._goal.copy(),
            grasped=self._grasped.copy(),
            finger_contacts=np.repeat(self._grasped[:, None], 2, axis=1),
            wrist_force=np.zeros((n, 3)),
            wrist_torque=np.zeros((n, 3)),
            step=self._step.copy(),
            task=self.task,
        )
