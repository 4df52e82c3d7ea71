"""`BatchedTaskEnv` on an engine-free double: a perfect servo and a glassware that never moves."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.layout import CONTROL_DT_S, JOINT_POS
from safechem_core.robot import kinematics
from safechem_core.tasks import Episode
from safechem_core.tasks.batched_env import BRAKE_DECEL_RAD_S2, BatchedTaskEnv, RawState
from safechem_core.testing import check_simulator


class PerfectServoEnv(BatchedTaskEnv):
    """Joints reach each applied target within the control step; the object stays put."""

    simulator = "perfect"

    def __init__(self, *args: object, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.q = np.tile(self.home, (self.n_envs, 1))
        self.qd = np.zeros((self.n_envs, 7))
        self.width = np.full(self.n_envs, 0.08)
        self.obj = np.zeros((self.n_envs, 3))
        self.applied: list[np.ndarray] = []

    def _reset_env(self, i: int, episode: Episode) -> None:
        self.q[i], self.qd[i], self.width[i] = self.home, 0.0, 0.08
        self.obj[i] = episode.object_start_m

    def _control_step(self, targets: np.ndarray) -> None:
        self.applied.append(targets.copy())
        self.qd = (targets[:, :7] - self.q) / CONTROL_DT_S
        self.q = targets[:, :7].copy()
        self.width = targets[:, 7].copy()

    def _read_env(self, i: int, raw: RawState) -> None:
        raw.joint_pos[i], raw.joint_vel[i] = self.q[i], self.qd[i]
        raw.finger_pos[i] = self.width[i] / 2
        raw.tcp_pos[i], raw.tcp_quat[i] = kinematics.fk(self.q[i])
        raw.object_pos[i] = self.obj[i]
        raw.object_quat[i] = (1.0, 0.0, 0.0, 0.0)


def test_the_double_meets_the_simulator_contract() -> None:
    check_simulator(lambda: PerfectServoEnv("pick_place", 2, 0))


def test_rate_limiter_keeps_speed_and_brakes_before_the_band_ends() -> None:
    env = PerfectServoEnv("lift", 1, 0)
    obs, _ = env.reset(seed=0)
    vmax = np.asarray(env.description.joint_vel_limit)
    hi = env.action_high[:7]
    for _ in range(150):
        obs, *_ = env.step(np.r_[np.full(7, 10.0), 0.08][None])
    steps = np.abs(np.diff(np.array([a[0, :7] for a in env.applied]), axis=0))
    assert np.all(steps <= vmax * CONTROL_DT_S + 1e-12)  # never faster than the limits
    np.testing.assert_allclose(obs[0, JOINT_POS], hi, atol=1e-12)  # it gets to the band's end
    # braking: a target `room` short of the end moved by at most sqrt(2 a room) dt (+ slack)
    applied = np.array([a[0, :7] for a in env.applied])
    room = hi - applied[:-1]
    bound = np.sqrt(2 * BRAKE_DECEL_RAD_S2 * room) * CONTROL_DT_S
    assert np.all(steps <= np.maximum(bound, 2 * BRAKE_DECEL_RAD_S2 * CONTROL_DT_S**2) + 1e-12)


def test_without_the_limiter_targets_are_only_clipped() -> None:
    env = PerfectServoEnv("lift", 2, 0, rate_limit=False)
    env.reset(seed=0)
    env.step(np.tile(np.r_[np.full(7, 10.0), 1.0], (2, 1)))
    np.testing.assert_array_equal(env.applied[0], np.tile(env.action_high, (2, 1)))
    with pytest.raises(ValueError, match=r"expected \(2,\) ints"):
        env.reset(seed=np.array([1, 2, 3]))  # one seed per env: 2 envs, 3 seeds
    with pytest.raises(ValueError, match="an int array"):
        env.reset(seed=np.zeros((2, 2), dtype=int))
