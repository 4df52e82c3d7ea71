"""The joint servos at the default physics step: a small step command is followed as the
servo's first-order lag says, torque-saturated or not, and the velocity readings say so.

At a 2 ms step the wrist joints' clamped servos chattered (the force flipped between +12 and
−12 N·m every physics step), so joint 7's velocity reading after a 16 mrad step was negative
while the joint moved forward; these tests fail at 2 ms.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

import safechem_core
from safechem_core.layout import CONTROL_DT_S, JOINT_POS, JOINT_VEL
from safechem_core.robot import load_description

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

DESC = load_description()


def _step_response(joint: int, step_rad: float, n_steps: int = 5, **cfg: float) -> np.ndarray:
    """Joint velocity readings (n_steps,) after a `step_rad` target step on one joint."""
    env = safechem_core.make_env("mujoco", "lift", n_envs=1, seed=0, **cfg)
    try:
        obs, _ = env.reset(seed=np.array([0]))
        target = obs[0, JOINT_POS].copy()
        target[joint] += step_rad
        action = np.concatenate([target, [0.08]])[None]
        return np.array([env.step(action)[0][0, JOINT_VEL][joint] for _ in range(n_steps)])
    finally:
        env.close()


def _first_order(joint: int, step_rad: float, n_steps: int = 5) -> np.ndarray:
    """The servo's lag kv / kp: v(t) = e0 · kp / kv · exp(−t kp / kv) at each control step."""
    rate = DESC.kp[joint] / DESC.kv[joint]
    t = CONTROL_DT_S * np.arange(1, n_steps + 1)
    return step_rad * rate * np.exp(-t * rate)


@pytest.mark.parametrize("joint", [4, 5, 6])
@pytest.mark.parametrize("step_rad", [0.0163, 0.05])
def test_wrist_step_follows_the_servo_lag(joint: int, step_rad: float) -> None:
    # 16 mrad asks kp · e = 33 N·m of a 12 N·m motor: saturated for the first milliseconds
    got = _step_response(joint, step_rad)
    want = _first_order(joint, step_rad)
    np.testing.assert_allclose(got, want, rtol=0.12)


def test_velocity_readings_converged_in_the_step() -> None:
    # halving the default step changes joint 7's readings by under 2 %
    default = _step_response(6, 0.0163)
    finer = _step_response(6, 0.0163, timestep_s=0.0005)
    np.testing.assert_allclose(default, finer, rtol=0.02)
