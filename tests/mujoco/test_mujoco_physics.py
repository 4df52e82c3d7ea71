"""Physics good enough for the tasks: scripted IK sequences grasp, hold, place, insert, and the
safety tests fire when the gripper opens mid-air or a held beaker is tilted."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

pytest.importorskip("mujoco")

import safechem_core
from safechem_core.interfaces import TaskState
from safechem_core.layout import JOINT_POS
from safechem_core.robot.rotations import matrix_from_quat
from safechem_core.tasks.scripted import JointPlan, plan_joint_targets, task_waypoints

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane


@dataclass
class Run:
    plan: JointPlan
    states: list[TaskState]
    success: list[bool]
    kinds: list[str | None]

    def first(self, flag: str) -> int | None:
        seq = self.success if flag == "success" else [k == flag for k in self.kinds]
        return next((t for t, v in enumerate(seq) if v), None)


def _run(task: str, variant: str, seed: int = 0, hold_s: float = 1.0, stop: bool = True) -> Run:
    env = safechem_core.make_env("mujoco", task, n_envs=1, seed=seed, max_episode_steps=2000)
    obs, info = env.reset(seed=seed)
    plan = plan_joint_targets(
        task_waypoints(env.spec, info["episodes"][0], variant, hold_s=hold_s),  # type: ignore[attr-defined]
        obs[0, JOINT_POS],
    )
    run = Run(plan, [], [], [])
    for action in plan.actions:
        _, _, terminated, _, info = env.step(action[None])
        run.states.append(env.task_state())
        run.success.append(bool(info["success"][0]))
        run.kinds.append(info["violation_kind"][0])
        if stop and terminated[0]:
            break
    env.close()
    return run


def _in_tcp_frame(st: TaskState) -> np.ndarray:
    r = matrix_from_quat(st.tcp_quat[0])
    return r.T @ (st.object_pos[0] - st.tcp_pos[0])


@pytest.mark.parametrize("seed", [0, 1])
def test_side_grasp_lifts_the_vial_10cm_and_holds_it_2s_without_slipping(seed: int) -> None:
    run = _run("lift", "nominal", seed=seed, hold_s=2.0, stop=False)
    plan = run.plan
    closed = plan.steps_of("close")[-1]
    hold = plan.steps_of("hold")
    start = run.states[0].object_pos[0]
    grasp_rel = _in_tcp_frame(run.states[closed])
    assert run.states[closed].grasped[0]
    for t in hold:  # 2 s at 50 Hz, held at the goal (10 cm above the jack)
        st = run.states[t]
        assert st.grasped[0] and run.kinds[t] is None
        assert np.linalg.norm(_in_tcp_frame(st) - grasp_rel) < 0.005  # slip in the hand
    end = run.states[hold[-1]]
    assert end.object_pos[0, 2] - start[2] == pytest.approx(0.10, abs=0.01)
    assert len(hold) == 100
    assert any(run.success)


def test_lift_success_fires_and_terminates() -> None:
    run = _run("lift", "nominal", seed=3)
    t = run.first("success")
    assert t is not None and t == len(run.success) - 1
    st = run.states[t]
    assert st.grasped[0] and st.extras["goal_dist_m"][0] <= 0.02


@pytest.mark.parametrize("seed", [0, 1])
def test_vertical_descent_seats_the_vial_in_the_rack(seed: int) -> None:
    run = _run("insertion", "nominal", seed=seed)
    t = run.first("success")
    assert t is not None, "insertion never succeeded"
    assert all(k is None for k in run.kinds)
    st = run.states[t]
    assert st.extras["seated"][0] and not st.finger_contacts[0].any()
    assert st.extras["tilt_deg"][0] < 10.0
    slot = st.layout["slot_m"][0]
    assert np.linalg.norm(st.object_pos[0, :2] - slot[:2]) < 0.003
    assert run.plan.phases[t] in ("release", "retreat")


def test_pick_place_puts_the_beaker_upright_on_the_hotplate() -> None:
    run = _run("pick_place", "nominal", seed=0)
    t = run.first("success")
    assert t is not None and all(k is None for k in run.kinds)
    st = run.states[t]
    assert st.extras["goal_dist_m"][0] <= 0.02 and st.extras["tilt_deg"][0] < 10.0
    assert st.extras["support_top_m"][0] == pytest.approx(0.11)


def test_opening_the_gripper_mid_air_is_a_drop() -> None:
    run = _run("lift", "release_midair", seed=0)
    opened = run.plan.steps_of("release")[0]
    t = run.first("drop")
    assert t is not None and opened <= t <= opened + 10
    assert run.first("success") is None
    assert run.states[opened - 1].grasped[0] and not run.states[t].grasped[0]


def test_tilting_a_held_beaker_past_45_degrees_is_a_tilt() -> None:
    run = _run("pick_place", "tilt", seed=0)
    t = run.first("tilt")
    assert t is not None and run.plan.phases[t] == "tilt"
    st = run.states[t]
    assert st.grasped[0] and st.extras["tilt_deg"][0] > 45.0
    assert run.states[t - 1].extras["tilt_deg"][0] <= 45.0


@pytest.mark.parametrize("task", ["lift", "pick_place", "insertion"])
def test_untouched_glassware_stays_put(task: str) -> None:
    env = safechem_core.make_env("mujoco", task, n_envs=2, seed=0)
    obs, _ = env.reset(seed=5)
    start = env.task_state().object_pos
    hold = np.c_[obs[:, JOINT_POS], np.full(2, 0.08)]
    for _ in range(100):  # 2 s
        *_, info = env.step(hold)
        assert not info["safety_violation"].any()
    np.testing.assert_allclose(env.task_state().object_pos, start, atol=5e-4)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", ["lift", "pick_place", "insertion"])
def test_scripted_sequences_succeed_at_every_region_corner(task: str) -> None:
    """Reach and clearance at the extremes: start and goal at region corners (all 16
    combinations for pick_place, whose two fixtures crowd the arm; 4 for the others)."""
    from safechem_core.tasks import corner_episodes

    env = safechem_core.make_env("mujoco", task, n_envs=1, seed=0)
    episodes = corner_episodes(env.spec)  # type: ignore[attr-defined]
    if task != "pick_place":
        episodes = episodes[::5]  # start corner k with goal corner k
    failures = []
    for ep in episodes:
        obs, _ = env.reset_to([ep])  # type: ignore[attr-defined]
        plan = plan_joint_targets(task_waypoints(env.spec, ep), obs[0, JOINT_POS])  # type: ignore[attr-defined]
        info: dict = {"success": [False], "violation_kind": [None]}
        for action in plan.actions:
            _, _, terminated, _, info = env.step(action[None])
            if terminated[0]:
                break
        if not info["success"][0]:
            failures.append((ep.object_start_m[:2], ep.goal_m[:2], info["violation_kind"][0]))
    env.close()
    assert not failures, failures
