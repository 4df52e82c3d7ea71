"""MuJoCo and PyBullet on the same inputs: episodes, layout, records, held poses, outcomes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("pybullet")

import safechem_core
from safechem_core.interfaces import TaskEnv
from safechem_core.layout import JOINT_POS, TCP_POS, TCP_QUAT
from safechem_core.robot import kinematics
from safechem_core.robot.rotations import quat_angle
from safechem_core.tasks import TASK_NAMES, load_task
from safechem_core.tasks.scripted import plan_joint_targets, task_waypoints

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

SIMS = ("mujoco", "pybullet")


def _pair(task: str, n_envs: int = 2, **kw: object) -> list[TaskEnv]:
    return [safechem_core.make_env(s, task, n_envs=n_envs, seed=0, **kw) for s in SIMS]


@pytest.mark.parametrize("task", TASK_NAMES)
def test_same_seed_gives_the_same_episodes_layout_and_records(task: str) -> None:
    envs = _pair(task, n_envs=3)
    resets = [env.reset(seed=17) for env in envs]
    (obs_m, info_m), (obs_b, info_b) = resets
    assert info_m["episodes"] == info_b["episodes"]  # the pydantic records, field by field
    assert info_m.keys() == info_b.keys()
    # object start and goal: the same floats, not merely close
    np.testing.assert_array_equal(obs_m[:, 23:29], obs_b[:, 23:29])
    st_m, st_b = (env.task_state() for env in envs)
    assert st_m.layout.keys() == st_b.layout.keys()
    for key in st_m.layout:
        np.testing.assert_array_equal(st_m.layout[key], st_b.layout[key], err_msg=key)
    assert st_m.extras.keys() == st_b.extras.keys()
    np.testing.assert_array_equal(st_m.goal_pos, st_b.goal_pos)
    hold = np.c_[obs_m[:, JOINT_POS], np.full(3, 0.08)]
    steps = [env.step(hold) for env in envs]
    assert steps[0][4].keys() == steps[1][4].keys()
    for env in envs:
        env.close()


def test_held_joint_targets_give_the_same_pose_in_both() -> None:
    """Targets held 2 s (100 control steps): TCP within 1 mm, joints within 1e-3 rad."""
    envs = _pair("lift", n_envs=2)
    for env in envs:
        env.reset(seed=4)
    home = np.asarray(envs[0].description.home)  # type: ignore[attr-defined]
    rng = np.random.default_rng(7)
    worst_q = worst_x = worst_fk = 0.0
    for _ in range(3):
        while True:  # targets whose links all stay 15 cm above the bench
            target = home + rng.uniform(-0.6, 0.6, size=(2, 7))
            if all(kinematics.fk_frames(t)[:, 2, 3].min() > 0.15 for t in target):
                break
        action = np.c_[target, np.full(2, 0.04)]
        for _ in range(100):
            obs = [env.step(action)[0] for env in envs]
        for o in obs:
            pos, quat = kinematics.fk(o[:, JOINT_POS])
            worst_fk = max(worst_fk, float(np.abs(pos - o[:, TCP_POS]).max()))
            assert float(quat_angle(quat, o[:, TCP_QUAT]).max()) < 1e-5
        worst_q = max(worst_q, float(np.abs(obs[0][:, JOINT_POS] - obs[1][:, JOINT_POS]).max()))
        dx = np.linalg.norm(obs[0][:, TCP_POS] - obs[1][:, TCP_POS], axis=1)
        worst_x = max(worst_x, float(dx.max()))
    print(
        f"\nMuJoCo vs PyBullet after 2 s holds: |dq| {worst_q:.2e} rad, |dTCP| "
        f"{worst_x * 1e3:.3f} mm; TCP vs DH FK {worst_fk:.1e} m"
    )
    assert worst_q < 1e-3 and worst_x < 1e-3 and worst_fk < 1e-5
    for env in envs:
        env.close()


def _outcomes(env: TaskEnv, plans: list, seed: int) -> tuple[list[str], dict]:
    """Replay the planned sequences; per env the first event (``success`` or the violation
    kind, ``none`` if neither happened) and the final task state's extras."""
    env.reset(seed=seed)
    length = max(len(p.actions) for p in plans)
    first: list[str | None] = [None] * env.n_envs
    for k in range(length):
        action = np.stack([p.actions[min(k, len(p.actions) - 1)] for p in plans])
        _, _, terminated, _, info = env.step(action)
        for i in np.flatnonzero(terminated):
            if first[i] is None:
                first[i] = "success" if info["success"][i] else info["violation_kind"][i]
        if all(f is not None for f in first):
            break
    return [f or "none" for f in first], env.task_state().extras


@pytest.mark.slow
@pytest.mark.parametrize(
    ("task", "variant", "expected"),
    [
        ("lift", "nominal", "success"),
        ("lift", "release_midair", "drop"),
        ("lift", "tilt", "tilt"),
        ("pick_place", "nominal", "success"),
        ("insertion", "nominal", "success"),
    ],
)
def test_scripted_sequences_have_the_same_outcome(task: str, variant: str, expected: str) -> None:
    spec = load_task(task)
    envs = _pair(task, n_envs=2)
    home = np.asarray(envs[0].description.home)  # type: ignore[attr-defined]
    _, info = envs[0].reset(seed=0)
    plans = [plan_joint_targets(task_waypoints(spec, ep, variant), home) for ep in info["episodes"]]
    results = {}
    for sim, env in zip(SIMS, envs):
        results[sim] = _outcomes(env, plans, seed=0)
        env.close()
    (out_m, ext_m), (out_b, ext_b) = results["mujoco"], results["pybullet"]
    print(f"\n{task}/{variant}: mujoco {out_m}, pybullet {out_b}")
    assert out_m == out_b == [expected] * 2
    if task == "insertion":  # the descent into the rack: both seat the vial, upright
        assert ext_m["seated"].all() and ext_b["seated"].all()
        assert np.all(ext_b["tilt_deg"] < 10.0)
