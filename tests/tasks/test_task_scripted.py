"""Scripted sequences: reachable for drawn episodes, and the targets reach the waypoints."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.robot import kinematics, load_description
from safechem_core.robot.rotations import quat_angle
from safechem_core.tasks import TASK_NAMES, EpisodeSampler, load_task
from safechem_core.tasks.scripted import (
    approach_dir,
    plan_joint_targets,
    side_grasp_quat,
    task_waypoints,
    top_grasp_quat,
)

HOME = np.asarray(load_description().home)


def test_grasp_orientations() -> None:
    from safechem_core.robot.rotations import matrix_from_quat

    r = matrix_from_quat(side_grasp_quat(75.0))
    np.testing.assert_allclose(r[:, 2], approach_dir(75.0), atol=1e-12)  # approach: TCP z
    assert abs(r[2, 1]) < 1e-12  # finger stroke (TCP y) horizontal
    assert r[2, 0] == pytest.approx(-1.0)  # hand x down
    np.testing.assert_allclose(matrix_from_quat(top_grasp_quat())[:, 2], [0, 0, -1], atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("name", TASK_NAMES)
def test_plans_reach_every_waypoint_within_the_limits(name: str) -> None:
    spec = load_task(name)
    kin = kinematics.kinematics_for(None)
    variants = ["nominal"] if name == "insertion" else ["nominal", "release_midair", "tilt"]
    for seed in range(2):
        ep = EpisodeSampler(spec, 1).draw(seed=seed)[0]
        for variant in variants:
            wps = task_waypoints(spec, ep, variant)
            plan = plan_joint_targets(wps, HOME)
            q = plan.actions[:, :7]
            assert np.all(q >= kin.lower) and np.all(q <= kin.upper)
            # no branch jumps, and every joint under 80 % of its velocity limit
            vmax = np.asarray(load_description().joint_vel_limit)
            assert np.all(np.abs(np.diff(q, axis=0)) / 0.02 <= 0.8 * vmax + 1e-9)
            ends = plan.waypoint_end
            assert len(ends) == len(wps)
            pos, quat = kinematics.fk(q[ends])
            np.testing.assert_allclose(pos, [w.pos for w in wps], atol=1e-5)
            assert np.all(quat_angle(quat, np.array([w.quat for w in wps])) < 1e-4)
            assert plan.phases[ends[-1]] == wps[-1].name


def test_nominal_sequences_end_where_the_task_wants() -> None:
    for name in TASK_NAMES:
        spec = load_task(name)
        ep = EpisodeSampler(spec, 1).draw(seed=0)[0]
        wps = {w.name: w for w in task_waypoints(spec, ep)}
        grasp = wps["close"].pos
        assert grasp[2] == pytest.approx(
            ep.object_start_m[2] - spec.object.height_m / 2 + spec.grasp.height_above_bottom_m
        )
        assert wps["close"].gripper_m == 0.0
        if name == "lift":
            assert (
                np.linalg.norm(wps["hold"].pos - grasp - (np.array(ep.goal_m) - ep.object_start_m))
                < 1e-12
            )
        else:
            assert wps["release"].gripper_m == pytest.approx(0.08)
            assert np.linalg.norm(wps["release"].pos[:2] - ep.goal_m[:2]) < 1e-12
