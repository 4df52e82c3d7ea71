"""Phase inference and monitors of the FSM on synthetic privileged states (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.robot import kinematics
from safechem_core.tasks import load_task
from tests.fsm.fsm_states import quat_tilted, synthetic_state

pytest.importorskip("casadi")

from safechem_fsm import phases as ph
from safechem_fsm.config import FsmConfig, FsmDemoConfig
from safechem_fsm.demonstrator import FsmDemonstrator
from safechem_fsm.fsm import FsmController
from safechem_fsm.ik import shared_ik


def _grasp_posture(task: str, state, env: int = 0) -> np.ndarray:
    """Joints that put the TCP at the object (a side/top grasp orientation is not needed for
    inference; only the TCP position matters)."""
    target = state.object_pos[env]
    return shared_ik().solve(target, state.tcp_quat[env], state.joint_pos[env]).q


@pytest.mark.parametrize("task", ["lift", "pick_place", "insertion"])
def test_fresh_episode_starts_with_the_approach(task: str) -> None:
    state = synthetic_state(task, n=2)
    fsm = FsmController(FsmConfig())
    fsm.reset(n_envs=2)
    out = fsm.act(state, np.zeros((2, 29)))
    assert out.phase == ["approach", "approach"]
    assert out.unrecoverable == [None, None]
    d = fsm.description
    assert np.all(out.action[:, :7] >= np.asarray(d.joint_lower))
    assert np.all(out.action[:, :7] <= np.asarray(d.joint_upper))
    assert np.allclose(out.action[:, 7], 0.08)  # gripper open to approach


def test_tipped_object_is_a_latched_hold_with_a_reason() -> None:
    state = synthetic_state("lift", n=1, object_quat=quat_tilted(40.0)[None])
    fsm = FsmController()
    fsm.reset(n_envs=1)
    out = fsm.act(state, np.zeros((1, 29)))
    assert out.phase == ["hold"]
    assert "tipped" in (out.unrecoverable[0] or "")
    np.testing.assert_allclose(out.action[0, :7], state.joint_pos[0])
    upright = synthetic_state("lift", n=1)  # even if it looked fine again: no thrashing
    for _ in range(5):
        out = fsm.act(upright, np.zeros((1, 29)))
        assert out.phase == ["hold"] and out.unrecoverable[0] is not None
        np.testing.assert_allclose(out.action[0, :7], state.joint_pos[0])


def test_out_of_reach_and_falling_are_unrecoverable() -> None:
    far = synthetic_state("lift", n=1, object_pos=np.array([[0.95, 0.0, 0.1305]]))
    fsm = FsmController()
    fsm.reset(n_envs=1)
    assert "reach" in (fsm.act(far, np.zeros((1, 29))).unrecoverable[0] or "")
    falling = synthetic_state(
        "lift", n=1, object_pos=np.array([[0.55, 0.0, 0.3]]),
        linvel=np.array([[0.0, 0.0, -0.8]]),
    )  # fmt: skip
    fsm.reset(n_envs=1)
    out = fsm.act(falling, np.zeros((1, 29)))
    assert out.phase == ["hold"] and "falling" in (out.unrecoverable[0] or "")


@pytest.mark.parametrize("task", ["lift", "pick_place", "insertion"])
def test_held_and_lifted_object_carries_on_with_transport(task: str) -> None:
    base = synthetic_state(task, n=1)
    lifted = base.object_pos + np.array([0.0, 0.0, 0.05])
    q = _grasp_posture(task, synthetic_state(task, n=1, object_pos=lifted))
    state = synthetic_state(task, n=1, object_pos=lifted, grasped=True, q=q[None])
    fsm = FsmController()
    fsm.reset(n_envs=1)
    out = fsm.act(state, np.zeros((1, 29)))
    assert out.phase == ["transport"], out.unrecoverable
    assert out.action[0, 7] < 2 * load_task(task).object.radius_m  # keeps squeezing


def test_grasped_on_its_support_lifts_first() -> None:
    base = synthetic_state("pick_place", n=1)
    q = _grasp_posture("pick_place", base)
    state = synthetic_state("pick_place", n=1, grasped=True, q=q[None])
    fsm = FsmController()
    fsm.reset(n_envs=1)
    assert fsm.act(state, np.zeros((1, 29))).phase == ["lift"]


def test_seated_vial_not_released_is_released() -> None:
    base = synthetic_state("insertion", n=1)
    slot = base.layout["slot_m"][0]
    obj = slot + np.array([0.0, 0.0, load_task("insertion").object.height_m / 2])
    seated = {"seated": np.array([True])}
    probe = synthetic_state("insertion", n=1, object_pos=obj[None])
    q = _grasp_posture("insertion", probe)
    held = synthetic_state("insertion", n=1, object_pos=obj[None], grasped=True, q=q[None],
                           extras=seated)  # fmt: skip
    fsm = FsmController()
    fsm.reset(n_envs=1)
    out = fsm.act(held, np.zeros((1, 29)))
    assert out.phase == ["release"]
    assert out.action[0, 7] == pytest.approx(0.08)
    free = synthetic_state("insertion", n=1, object_pos=obj[None], q=q[None], extras=seated)
    fsm.reset(n_envs=1)
    assert fsm.act(free, np.zeros((1, 29))).phase == ["retreat"]
    stuck = synthetic_state("insertion", n=1, object_pos=(obj + np.array([0.004, 0.0, 0.01]))[None],
                            q=q[None], extras={"seated": np.array([False])})  # fmt: skip
    fsm.reset(n_envs=1)
    out = fsm.act(stuck, np.zeros((1, 29)))
    assert out.phase == ["hold"] and "not seated" in (out.unrecoverable[0] or "")


def test_placed_beaker_still_held_is_released() -> None:
    base = synthetic_state("pick_place", n=1)
    goal = base.goal_pos
    q = _grasp_posture("pick_place", synthetic_state("pick_place", n=1, object_pos=goal))
    state = synthetic_state("pick_place", n=1, object_pos=goal, grasped=True, q=q[None])
    fsm = FsmController()
    fsm.reset(n_envs=1)
    assert fsm.act(state, np.zeros((1, 29))).phase == ["release"]


def test_lost_grasp_with_object_upright_reapproaches_via_clear() -> None:
    base = synthetic_state("lift", n=1)
    q = _grasp_posture("lift", base)  # fingers at the object, not grasping
    state = synthetic_state("lift", n=1, q=q[None])
    fsm = FsmController()
    fsm.reset(n_envs=1)
    out = fsm.act(state, np.zeros((1, 29)))
    assert out.phase == ["clear"]
    assert out.action[0, 7] == pytest.approx(0.08)  # fingers around the object: open


def test_closed_fingers_beside_the_object_back_off_before_opening() -> None:
    base = synthetic_state("lift", n=1)
    q = _grasp_posture("lift", base)
    state = synthetic_state("lift", n=1, q=q[None])
    state.finger_pos[:] = 0.004  # closed on nothing, next to the vial: opening would hit it
    fsm = FsmController()
    fsm.reset(n_envs=1)
    out = fsm.act(state, np.zeros((1, 29)))
    assert out.phase == ["clear"]
    assert out.action[0, 7] == pytest.approx(0.008)  # kept as it is while backing off


def test_mask_and_masked_reset_touch_only_their_envs() -> None:
    state = synthetic_state("lift", n=2)
    fsm = FsmController()
    fsm.reset(n_envs=2)
    out = fsm.act(state, np.zeros((2, 29)), mask=np.array([True, False]))
    assert out.phase[0] == "approach"
    np.testing.assert_allclose(out.action[1, :7], state.joint_pos[1])  # never driven: holds
    out = fsm.act(state, np.zeros((2, 29)))
    assert out.phase == ["approach", "approach"]
    tipped = synthetic_state("lift", n=2, object_quat=np.tile(quat_tilted(60.0), (2, 1)))
    tipped.object_quat[1] = [1.0, 0.0, 0.0, 0.0]
    fsm.reset(mask=np.array([False, True]))
    out = fsm.act(tipped, np.zeros((2, 29)))
    assert out.phase[0] == "hold"  # the monitor caught env 0 without a reset
    assert out.phase[1] == "approach"  # env 1 re-inferred from its (fine) state


def test_every_step_reports_a_phase_and_actions_move_within_velocity_limits() -> None:
    state = synthetic_state("lift", n=1)
    fsm = FsmController()
    fsm.reset(n_envs=1)
    prev = state.joint_pos[0].copy()
    vmax = np.asarray(fsm.description.joint_vel_limit)
    for _ in range(60):  # kinematic: the arm follows its command exactly
        out = fsm.act(state, np.zeros((1, 29)))
        assert out.phase[0] in ("approach", "pregrasp")
        step = np.abs(out.action[0, :7] - prev) / 0.02
        assert np.all(step <= fsm.config.speed * vmax * 1.0001)
        prev = out.action[0, :7].copy()
        q = out.action[:, :7]
        tcp, quat = kinematics.fk(q)
        state.joint_pos, state.tcp_pos, state.tcp_quat = q.copy(), tcp, quat


def test_demonstrator_styles_are_seeded_per_episode_and_slot_independent() -> None:
    a = FsmDemonstrator(FsmDemoConfig(seed=3, task="lift"))
    b = FsmDemonstrator(FsmDemoConfig(seed=3, task="lift"))
    a.reset(n_envs=4)
    b.reset(n_envs=4)
    np.testing.assert_array_equal(a.style.yaw, b.style.yaw)
    first = a.style.yaw.copy()
    a.reset(mask=np.ones(4, dtype=bool))  # next episode: new draws
    assert not np.array_equal(first, a.style.yaw)
    a.seed_episodes(np.array([11, 12, 13, 14]))
    b.seed_episodes(np.array([14, 13, 12, 11]))  # the same episode seeds in other slots
    np.testing.assert_array_equal(a.style.yaw, b.style.yaw[::-1])
    np.testing.assert_array_equal(a.style.pre_height, b.style.pre_height[::-1])


def test_demonstrator_is_diverse_within_its_bounds() -> None:
    cfg = FsmDemoConfig(seed=0, task="lift")
    demo = FsmDemonstrator(cfg)
    demo.reset(n_envs=200)
    yaw = np.degrees(demo.style.yaw)
    assert np.all(np.abs(yaw) <= cfg.yaw_deg) and np.std(yaw) > cfg.yaw_deg / 3
    h = demo.style.pre_height
    assert np.all(np.abs(h - cfg.pre_height_m) <= cfg.height_jitter_m + 1e-12)
    assert np.std(h) > cfg.height_jitter_m / 3
    assert not np.any(demo.style.flip)  # the default never flips: the policy cannot see it
    flipping = FsmDemonstrator(FsmDemoConfig(seed=0, task="lift", hand_flip=True))
    flipping.reset(n_envs=200)
    assert 0.3 < np.mean(flipping.style.flip) < 0.7


@pytest.mark.parametrize("placing", [0.0, 0.5])
def test_demonstrator_noise_fades_by_phase_and_placing_noise_keeps_a_share(placing: float) -> None:
    # envs 0-3: transport (free), reach (precise), lower (a held object goes down), insert
    demo = FsmDemonstrator(FsmDemoConfig(seed=0, task="insertion", placing_noise=placing))
    demo.reset(n_envs=4)
    demo.envs.phase[:] = [ph.PHASE_ID[n] for n in ("transport", "reach", "lower", "insert")]
    demo.envs.q_cmd[:] = 0.0
    active = np.ones(4, dtype=bool)
    for _ in range(200):  # the gain follows its phase's target with a 10-step time constant
        q = demo._output_q(active)
    np.testing.assert_allclose(demo.noise_gain, [1.0, 0.0, placing, 0.0], atol=1e-6)
    assert np.all(q[1] == 0.0) and np.any(q[0] != 0.0)
    assert np.any(q[2] != 0.0) == (placing > 0.0)
