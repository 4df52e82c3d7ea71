"""Doubles on the FP3's joint space for the envelope tests: a kinematic arm and scripted parts.

The toy doubles of safechem_core.testing are not the FP3 (their joints 4 and 6 sit at 0 rad,
outside the FP3 range), so the envelope's FP3 limits are exercised with these instead.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from safechem_core.interfaces import (
    BackupController,
    BackupOutput,
    EstimatorOutput,
    SwitchDecision,
    Switcher,
    TaskState,
    UncertaintyEstimator,
)
from safechem_core.layout import CONTROL_DT_S, GRIPPER, JOINT_POS, JOINT_VEL, OBS_DIM
from safechem_core.robot import load_description

FP3 = load_description()
HOME = np.asarray(FP3.home)
LOWER = np.asarray(FP3.command_lower)
UPPER = np.asarray(FP3.command_upper)
VMAX = np.asarray(FP3.joint_vel_limit)
STEP = VMAX * CONTROL_DT_S  # one period's velocity bound (rad)


def fp3_state(
    q: np.ndarray, qd: np.ndarray | None = None, width: np.ndarray | None = None
) -> TaskState:
    n = q.shape[0]
    z3 = np.zeros((n, 3))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    w = np.full(n, 0.08) if width is None else width
    return TaskState(
        joint_pos=q.copy(),
        joint_vel=np.zeros((n, 7)) if qd is None else qd.copy(),
        finger_pos=np.repeat(w[:, None] / 2.0, 2, axis=1),
        tcp_pos=z3.copy(),
        tcp_quat=quat,
        object_pos=z3.copy(),
        object_quat=quat.copy(),
        object_linvel=z3.copy(),
        object_angvel=z3.copy(),
        goal_pos=z3.copy(),
        grasped=np.zeros(n, bool),
        finger_contacts=np.zeros((n, 2), bool),
        wrist_force=z3.copy(),
        wrist_torque=z3.copy(),
        step=np.zeros(n, np.int64),
    )


def fp3_obs(state: TaskState) -> np.ndarray:
    obs = np.zeros((state.n_envs, OBS_DIM))
    obs[:, 3] = 1.0
    obs[:, GRIPPER] = state.finger_pos
    obs[:, JOINT_POS] = state.joint_pos
    obs[:, JOINT_VEL] = state.joint_vel
    return obs


class Fp3Arm:
    """A kinematic FP3: each joint moves toward its target at most at its velocity limit."""

    def __init__(self, n_envs: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.q = HOME + rng.uniform(-0.2, 0.2, (n_envs, 7))
        self.qd = np.zeros((n_envs, 7))
        self.width = np.full(n_envs, 0.08)

    def state(self) -> TaskState:
        return fp3_state(self.q, self.qd, self.width)

    def step(self, action: np.ndarray) -> None:
        assert np.all(np.isfinite(action))
        dq = np.clip(action[:, :7] - self.q, -STEP, STEP)
        self.qd = dq / CONTROL_DT_S
        self.q = self.q + dq
        self.width = np.clip(action[:, 7], 0.0, 0.08)


def toward(q: np.ndarray, goal: np.ndarray, fraction: float = 0.5) -> np.ndarray:
    """`(n, 8)`: one period toward `goal`, gripper 0.04: a tenth of the way, at most `fraction`
    of the velocity limits, so the speed falls off smoothly near the goal (no hard stop)."""
    a = np.empty((q.shape[0], 8))
    a[:, :7] = q + np.clip(0.1 * (goal - q), -fraction * STEP, fraction * STEP)
    a[:, 7] = 0.04
    return a


class ScriptedEstimator(UncertaintyEstimator):
    """Returns whatever `make(obs)` builds (an EstimatorOutput, or anything at all)."""

    n_members = 2

    def __init__(self, make: Callable[[np.ndarray], Any]) -> None:
        self.make = make

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        out: EstimatorOutput = self.make(obs)
        return out


def good_output(action: np.ndarray) -> EstimatorOutput:
    n = action.shape[0]
    return EstimatorOutput(action, np.full((n, 8), 1e-8), np.stack([action, action]))


class ScriptedBackup(BackupController):
    """Returns whatever `make(state, obs, mask)` builds."""

    robot = "fp3"

    def __init__(self, make: Callable[[TaskState, np.ndarray, np.ndarray], Any]) -> None:
        self.make = make

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        out: BackupOutput = self.make(state, obs, mask if mask is not None else np.ones(1, bool))
        return out


def home_backup(state: TaskState, obs: np.ndarray, mask: np.ndarray) -> BackupOutput:
    n = state.n_envs
    return BackupOutput(toward(state.joint_pos, HOME), ["home"] * n, [None] * n)


class NeverSwitch(Switcher):
    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        pass

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        n, a = sigma2.shape
        return SwitchDecision(np.zeros((n, a), bool), np.zeros((n, a), np.int64), np.zeros(n, bool))
