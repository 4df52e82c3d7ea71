"""The PyBullet task env: conformance kit, kinematics, seeding, resets, gym view, render."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pybullet")

import safechem_core
from safechem_core.errors import ConfigError
from safechem_core.layout import GOAL_POS, JOINT_POS, OBJECT_POS, TCP_POS, TCP_QUAT
from safechem_core.robot import kinematics, load_description
from safechem_core.robot.rotations import quat_angle
from safechem_core.tasks import TASK_NAMES, draw_episode, env_stream, load_task
from safechem_core.testing import check_simulator

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane


def _env(task: str = "lift", n_envs: int = 2, **kw):  # type: ignore[no-untyped-def]
    return safechem_core.make_env("pybullet", task, n_envs=n_envs, seed=0, **kw)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_conformance_kit(task: str) -> None:
    check_simulator(lambda: safechem_core.make_env("pybullet", task, n_envs=2, seed=0))


def test_plugin_registers_without_importing_pybullet() -> None:
    code = (
        "import sys, safechem_core\n"
        "assert 'pybullet' in safechem_core.available('simulator')\n"
        "from safechem_core.plugins import get_host\n"
        "print(get_host().config_model('simulator', 'pybullet').__name__)\n"
        "assert 'pybullet' not in sys.modules, 'registering imported pybullet'\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "PybulletConfig"


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="does not divide"):
        _env(timestep_s=1.0 / 240.0)
    with pytest.raises(ConfigError, match="camera"):
        _env(camera="top")


def test_reported_tcp_pose_is_the_dh_forward_kinematics() -> None:
    env = _env("lift", n_envs=2)
    obs, _ = env.reset(seed=1)
    lo, hi = env.action_low, env.action_high
    rng = np.random.default_rng(0)
    worst_pos = worst_rot = 0.0
    for _ in range(3):
        target = np.c_[rng.uniform(lo[:7], hi[:7], size=(2, 7)), np.full(2, 0.04)]
        for _ in range(10):  # while moving and after settling
            obs, *_ = env.step(target)
            pos, quat = kinematics.fk(obs[:, JOINT_POS])
            worst_pos = max(worst_pos, float(np.abs(pos - obs[:, TCP_POS]).max()))
            worst_rot = max(worst_rot, float(quat_angle(obs[:, TCP_QUAT], quat).max()))
    print(f"\nPyBullet TCP vs DH FK of the reported joints: {worst_pos:.1e} m, {worst_rot:.1e} rad")
    assert worst_pos < 1e-5 and worst_rot < 1e-5
    env.close()


def test_seeding_uses_the_sdk_streams() -> None:
    env = _env("insertion", n_envs=3)
    obs, _ = env.reset(seed=42)
    spec = load_task("insertion")
    for i in range(3):  # env i draws from SeedSequence(42, spawn_key=(i,)), not PyBullet
        ep = draw_episode(spec, env_stream(42, i))
        np.testing.assert_array_equal(obs[i, OBJECT_POS], ep.object_start_m)
        np.testing.assert_array_equal(obs[i, GOAL_POS], ep.goal_m)
    # one seed per env: env i gets the episode a single env reset with seed[i] gets
    obs, _ = env.reset(seed=np.array([7, 8, 9]))
    for i, s in enumerate((7, 8, 9)):
        ep = draw_episode(spec, env_stream(s, 0))
        np.testing.assert_array_equal(obs[i, OBJECT_POS], ep.object_start_m)
    env.close()


def test_a_reset_replays_an_episode_bit_for_bit_after_other_episodes() -> None:
    """reset restores the saved physics state: a used env retraces a fresh one exactly."""

    def run(env) -> np.ndarray:  # type: ignore[no-untyped-def]
        obs, _ = env.reset(seed=5)
        rng = np.random.default_rng(1)
        for _ in range(15):
            act = np.c_[obs[:, JOINT_POS] + rng.normal(0, 0.05, (2, 7)), np.full(2, 0.03)]
            obs, *_ = env.step(act)
        return obs

    fresh, used = _env("pick_place"), _env("pick_place")
    used.reset(seed=9)
    for _ in range(20):
        used.step(np.tile(np.r_[used.action_high[:7], 0.0], (2, 1)))
    np.testing.assert_array_equal(run(fresh), run(used))
    fresh.close()
    used.close()


def test_masked_reset_and_truncation() -> None:
    env = _env("lift", n_envs=3, max_episode_steps=3)
    obs, _ = env.reset(seed=0)
    hold = np.c_[obs[:, JOINT_POS] + 0.02, np.full(3, 0.08)]
    flags = [env.step(hold)[3] for _ in range(4)]
    assert [bool(f[0]) for f in flags] == [False, False, True, True]
    obs = env.step(hold)[0]
    new, info = env.reset(mask=np.array([False, True, False]))
    np.testing.assert_array_equal(new[[0, 2]], obs[[0, 2]])
    assert not np.array_equal(new[1], obs[1])
    assert env.task_state().step.tolist() == [5, 0, 5]
    assert info["violation_kind"] == [None, None, None]
    env.close()


def test_gym_view_runs_pybullet() -> None:
    pytest.importorskip("gymnasium")
    env = safechem_core.gym_env("pybullet", "lift", seed=0, render_mode="rgb_array")
    obs, info = env.reset(seed=3)
    assert obs.shape == (29,) and obs.dtype == np.float64
    ep = draw_episode(load_task("lift"), env_stream(3, 0))
    np.testing.assert_array_equal(obs[OBJECT_POS], ep.object_start_m)
    action = np.r_[obs[JOINT_POS], 0.08]
    assert env.action_space.contains(action)
    obs, reward, terminated, truncated, info = env.step(action)
    assert isinstance(reward, float) and terminated is False and truncated is False
    assert info["success"] is False and info["violation_kind"] is None
    frame = env.render()
    assert frame.shape == (360, 480, 3)
    env.close()


def test_render_gives_rgb_frames_of_the_scene() -> None:
    env = _env("pick_place", n_envs=2, render_width=96, render_height=64, camera="side")
    env.reset(seed=0)
    frame = env.render(env_index=1)
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # a scene, not a blank image
    with pytest.raises(ValueError, match="env_index"):
        env.render(env_index=2)
    env.close()


def test_close_is_idempotent_and_frees_the_clients() -> None:
    import pybullet as p

    env = _env("lift", n_envs=2)
    clients = [s.client_id for s in env.scenes]  # type: ignore[attr-defined]
    env.close()
    env.close()
    assert not any(p.isConnected(physicsClientId=c) for c in clients)


def test_rate_limited_targets_keep_joints_inside_their_limits() -> None:
    """Without the shared rate limiter PyBullet's servos (no rotor armature) run a joint sent
    far beyond the command band into its hard stop; with it no joint passes the band by more
    than 1e-3 rad nor exceeds its velocity limit by more than 5 %."""
    desc = load_description()
    vmax = np.asarray(desc.joint_vel_limit)
    worst = {}
    for limited in (True, False):
        env = _env("lift", n_envs=1, rate_limit=limited)
        obs, _ = env.reset(seed=0)
        lo, hi = env.action_low[:7], env.action_high[:7]
        over, speed = 0.0, 0.0
        for sign in (1.0, -1.0, 1.0):
            wild = np.r_[np.where(np.arange(7) % 2 == 0, sign, -sign) * 10.0, 0.08][None]
            for _ in range(40):
                obs, *_ = env.step(wild)
                q = obs[0, JOINT_POS]
                over = max(over, float(np.max(q - hi)), float(np.max(lo - q)))
                speed = max(speed, float(np.max(np.abs(obs[0, 16:23]) / vmax)))
        worst[limited] = (over, speed)
        env.close()
    print(f"\nPyBullet past the command band / peak speed over the limit: {worst}")
    assert worst[True][0] < 1e-3 and worst[True][1] < 1.05
    assert worst[False][0] > worst[True][0]
