"""The MuJoCo task env: conformance kit, kinematics, limits, seeding, errors, state, render."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

import safechem_core
from safechem_core.errors import ConfigError, RenderUnavailable
from safechem_core.layout import GOAL_POS, JOINT_POS, OBJECT_POS, TCP_POS, TCP_QUAT
from safechem_core.robot import kinematics, load_description
from safechem_core.robot.rotations import quat_angle
from safechem_core.tasks import TASK_NAMES, draw_episode, env_stream, load_task
from safechem_core.testing import check_simulator

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane


def _env(task: str = "lift", n_envs: int = 2, **kw):  # type: ignore[no-untyped-def]
    return safechem_core.make_env("mujoco", task, n_envs=n_envs, seed=0, **kw)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_conformance_kit(task: str) -> None:
    check_simulator(lambda: safechem_core.make_env("mujoco", task, n_envs=2, seed=0))


def test_plugin_registers_without_importing_mujoco() -> None:
    code = (
        "import sys, safechem_core\n"
        "assert 'mujoco' in safechem_core.available('simulator')\n"
        "from safechem_core.plugins import get_host\n"
        "print(get_host().config_model('simulator', 'mujoco').__name__)\n"
        "assert 'mujoco' not in sys.modules, 'registering imported mujoco'\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "MujocoConfig"


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="does not divide"):
        _env(timestep_s=0.003)
    with pytest.raises(ConfigError, match="timestep_sec"):
        _env(timestep_sec=0.002)


def test_reported_tcp_pose_is_the_dh_forward_kinematics() -> None:
    env = _env("lift", n_envs=3)
    obs, _ = env.reset(seed=1)
    lo, hi = env.action_low, env.action_high
    rng = np.random.default_rng(0)
    worst_pos, worst_rot = 0.0, 0.0
    for _ in range(4):
        target = np.c_[rng.uniform(lo[:7], hi[:7], size=(3, 7)), np.full(3, 0.04)]
        for _ in range(15):  # while moving and after settling
            obs, *_ = env.step(target)
            pos, quat = kinematics.fk(obs[:, JOINT_POS])
            worst_pos = max(worst_pos, float(np.abs(pos - obs[:, TCP_POS]).max()))
            worst_rot = max(worst_rot, float(quat_angle(obs[:, TCP_QUAT], quat).max()))
    assert worst_pos < 1e-5 and worst_rot < 1e-5
    env.close()


def test_joint_positions_never_leave_the_limits() -> None:
    env = _env("lift", n_envs=4)
    obs, _ = env.reset(seed=2)
    desc = env.description  # type: ignore[attr-defined]
    lo, hi = np.asarray(desc.joint_lower), np.asarray(desc.joint_upper)
    rng = np.random.default_rng(1)
    for _ in range(12):  # slam between far-outside targets (the arm even hits the bench)
        wild = np.where(rng.random((4, 8)) < 0.5, -10.0, 10.0)
        for _ in range(20):
            obs, *_ = env.step(wild)
            q = obs[:, JOINT_POS]
            assert np.all(q >= lo) and np.all(q <= hi), (q.min(0) - lo, hi - q.max(0))
    # the gripper, commanded far outside 0..0.08 m with the arm clear of everything
    obs, _ = env.reset(seed=2)
    home = obs[:, JOINT_POS]
    for width in (-1.0, 1.0, -1.0):
        for _ in range(25):
            obs, *_ = env.step(np.c_[home, np.full(4, width)])
            # finger limits are soft constraints in MuJoCo: allow a fraction of a millimetre
            assert np.all((obs[:, 7:9] >= -5e-4) & (obs[:, 7:9] <= 0.04 + 5e-4)), obs[:, 7:9]
    env.close()


def test_seeding_reproduces_initial_observations_and_uses_the_sdk_streams() -> None:
    a, b = _env("insertion", n_envs=3), _env("insertion", n_envs=3)
    oa, _ = a.reset(seed=42)
    ob, _ = b.reset(seed=42)
    np.testing.assert_array_equal(oa, ob)
    spec = load_task("insertion")
    for i in range(3):  # env i draws from SeedSequence(42, spawn_key=(i,)), not MuJoCo
        ep = draw_episode(spec, env_stream(42, i))
        np.testing.assert_allclose(oa[i, OBJECT_POS], ep.object_start_m, atol=1e-12)
        np.testing.assert_allclose(oa[i, GOAL_POS], ep.goal_m, atol=1e-12)
    oc, _ = a.reset()  # no seed: the streams continue
    assert not np.array_equal(oc[:, OBJECT_POS], oa[:, OBJECT_POS])
    a.close()
    b.close()


def test_hundred_seeds_span_the_start_and_goal_squares() -> None:
    env = _env("pick_place", n_envs=1)
    spec = load_task("pick_place")
    obs = np.array([env.reset(seed=s)[0][0] for s in range(100)])
    for block, region in ((OBJECT_POS, spec.start_region), (GOAL_POS, spec.goal_region)):
        xy = obs[:, block][:, :2]
        lo, hi = np.asarray(region.low), np.asarray(region.high)
        assert np.all(xy.min(0) - lo < 0.015) and np.all(hi - xy.max(0) < 0.015)
        assert np.all(xy.min(0) >= lo - 1e-3) and np.all(xy.max(0) <= hi + 1e-3)
    env.close()


def test_reset_to_replays_a_drawn_episode() -> None:
    env = _env("pick_place", n_envs=2)
    obs, info = env.reset(seed=9)
    episodes = info["episodes"]
    other = _env("pick_place", n_envs=2)
    other.reset(seed=1)
    replay, _ = other.reset_to(episodes)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(replay, obs)
    env.close()
    other.close()


def test_bad_actions_are_refused_before_the_physics() -> None:
    env = _env("lift", n_envs=2)
    obs, _ = env.reset(seed=0)
    hold = np.c_[obs[:, JOINT_POS], np.full(2, 0.08)]
    with pytest.raises(ValueError, match=r"\(2, 8\)"):
        env.step(hold[:, :7])
    bad = hold.copy()
    bad[1, 3] = np.nan
    before = env.task_state()
    with pytest.raises(ValueError, match=r"rows \[1\] contain NaN"):
        env.step(bad)
    after = env.task_state()
    np.testing.assert_array_equal(before.joint_pos, after.joint_pos)
    np.testing.assert_array_equal(before.step, after.step)
    env.close()


def test_task_state_is_complete_and_matches_the_observation() -> None:
    env = _env("insertion", n_envs=2)
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step(np.c_[obs[:, JOINT_POS], np.full(2, 0.08)])
    st = env.task_state()
    n = 2
    shapes = {
        "joint_pos": (n, 7),
        "joint_vel": (n, 7),
        "finger_pos": (n, 2),
        "tcp_pos": (n, 3),
        "tcp_quat": (n, 4),
        "object_pos": (n, 3),
        "object_quat": (n, 4),
        "object_linvel": (n, 3),
        "object_angvel": (n, 3),
        "goal_pos": (n, 3),
        "grasped": (n,),
        "finger_contacts": (n, 2),
        "wrist_force": (n, 3),
        "wrist_torque": (n, 3),
        "step": (n,),
    }
    for name, shape in shapes.items():
        value = getattr(st, name)
        assert value.shape == shape, name
        assert np.all(np.isfinite(value.astype(float))), name
    np.testing.assert_array_equal(st.tcp_pos, obs[:, TCP_POS])
    np.testing.assert_array_equal(st.finger_pos, obs[:, 7:9])
    np.testing.assert_array_equal(st.joint_vel, obs[:, 16:23])
    np.testing.assert_array_equal(st.step, [1, 1])
    assert st.task == "insertion"
    for key in (
        "slot_m",
        "slot_radius_m",
        "slot_depth_m",
        "object_radius_m",
        "object_height_m",
        "start_top_m",
        "goal_top_m",
        "start_fixture_m",
        "goal_fixture_m",
    ):
        assert st.layout[key].shape[0] == n, key
    for key in ("tilt_deg", "height_above_support_m", "seated", "held", "success_count"):
        assert st.extras[key].shape == (n,), key
    # the hand weighs ~0.76 kg with its fingers: the wrist sensor carries that load at rest
    assert 5.0 < float(np.linalg.norm(st.wrist_force[0])) < 12.0
    env.close()


def test_truncation_at_max_episode_steps_without_auto_reset() -> None:
    env = _env("lift", n_envs=2, max_episode_steps=3)
    obs, _ = env.reset(seed=0)
    hold = np.c_[obs[:, JOINT_POS], np.full(2, 0.08)]
    flags = [env.step(hold)[3] for _ in range(4)]
    assert [bool(f[0]) for f in flags] == [False, False, True, True]
    assert load_task("lift").max_episode_steps == 300
    env.close()


def test_masked_reset_keeps_the_other_envs() -> None:
    env = _env("pick_place", n_envs=3)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(np.c_[obs[:, JOINT_POS] + 0.02, np.full(3, 0.08)])
    mask = np.array([False, True, False])
    new, _ = env.reset(mask=mask)
    np.testing.assert_array_equal(new[[0, 2]], obs[[0, 2]])
    assert not np.array_equal(new[1], obs[1])
    assert env.task_state().step.tolist() == [3, 0, 3]
    env.close()


def test_render_gives_rgb_frames() -> None:
    env = _env("pick_place", n_envs=2, render_width=96, render_height=64)
    env.reset(seed=0)
    try:
        frame = env.render(env_index=1)
    except RenderUnavailable as exc:
        pytest.skip(f"no OpenGL backend on this machine: {exc}")
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # a scene, not a blank image
    with pytest.raises(ValueError, match="env_index"):
        env.render(env_index=2)
    env.close()


def test_targets_are_rate_limited_to_the_velocity_limits() -> None:
    vmax = np.asarray(load_description().joint_vel_limit)
    speeds = {}
    for limited in (True, False):
        env = _env("lift", n_envs=1, rate_limit=limited)
        obs, _ = env.reset(seed=0)
        target = np.r_[obs[0, JOINT_POS], 0.08]
        target[0] = 2.5  # swing joint 1 by 2.5 rad, high above the bench
        peak = 0.0
        for _ in range(120):
            obs, *_ = env.step(target[None])
            peak = max(peak, float(np.abs(obs[0, 16])))
        assert obs[0, 9] == pytest.approx(2.5, abs=1e-3)  # it still gets there
        speeds[limited] = peak
        env.close()
    assert speeds[True] <= 1.05 * vmax[0] < speeds[False]
