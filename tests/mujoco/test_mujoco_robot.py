"""The MuJoCo FP3 against the numpy kinematics, its servos, limits and gripper."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from safechem_mujoco.config import DEFAULT_TIMESTEP_S  # noqa: E402
from safechem_mujoco.robot import add_fp3, build_robot_spec  # noqa: E402

from safechem_core.robot import kinematics as kin  # noqa: E402
from safechem_core.robot import load_description  # noqa: E402
from safechem_core.robot.rotations import quat_angle, quat_from_matrix, tilt_angle  # noqa: E402

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

DESC = load_description()
LOWER, UPPER = np.array(DESC.joint_lower), np.array(DESC.joint_upper)
CMD_LO, CMD_HI = np.array(DESC.command_lower), np.array(DESC.command_upper)
DT = DEFAULT_TIMESTEP_S


@pytest.fixture(scope="module")
def robot():  # type: ignore[no-untyped-def]
    spec, handles = build_robot_spec(timestep=DT)
    model = spec.compile()
    return model, handles


def _reset(model, handles, q=DESC.home, width=0.08):  # type: ignore[no-untyped-def]
    data = mujoco.MjData(model)
    data.qpos[handles.qpos_indices(model)] = q
    data.qpos[handles.finger_qpos_indices(model)] = width / 2
    data.ctrl[handles.actuator_indices(model)] = [*q, width]
    mujoco.mj_forward(model, data)
    return data


def _collision_free_targets(model, handles, n: int, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Random in-band targets whose pose touches nothing (the floor), with 5 cm clearance."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(CMD_LO, CMD_HI)
        data = _reset(model, handles, q)
        if data.ncon == 0 and kin.fk_frames(q)[:, 2, 3].min() > 0.15:
            out.append(q)
    return np.array(out)


def _hold(model, data, handles, target, width, seconds):  # type: ignore[no-untyped-def]
    data.ctrl[handles.actuator_indices(model)] = [*target, width]
    qa = handles.qpos_indices(model)
    lo, hi = np.full(7, np.inf), np.full(7, -np.inf)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        lo, hi = np.minimum(lo, data.qpos[qa]), np.maximum(hi, data.qpos[qa])
    mujoco.mj_forward(model, data)  # poses of the final qpos (mj_step leaves them one step old)
    return lo, hi


def test_names_and_model_settings(robot) -> None:  # type: ignore[no-untyped-def]
    model, h = robot
    for name in (*h.joints, *h.finger_joints):
        model.joint(name)
    for name in (*h.actuators, h.gripper_actuator):
        model.actuator(name)
    for name in (h.tcp_site, h.flange_site):
        model.site(name)
    for name in (h.wrist_force, h.wrist_torque):
        model.sensor(name)
    for name in h.pad_geoms:
        assert model.geom(name).condim[0] == DESC.fingers.pad_condim
        np.testing.assert_allclose(model.geom(name).friction, DESC.fingers.pad_friction)
    moving = [*h.link_bodies, h.hand_body, *h.finger_bodies]
    assert all(model.body_gravcomp[model.body(b).id] == 1.0 for b in moving)
    np.testing.assert_allclose(
        [model.body(b).mass[0] for b in h.link_bodies], [link.mass for link in DESC.links]
    )
    np.testing.assert_allclose(model.jnt_range[h.qpos_indices(model)], np.c_[LOWER, UPPER])
    np.testing.assert_allclose(model.dof_armature[h.qvel_indices(model)], DESC.armature)
    np.testing.assert_allclose(model.dof_frictionloss[h.qvel_indices(model)], DESC.frictionloss)
    ai = h.actuator_indices(model)
    np.testing.assert_allclose(model.actuator_gainprm[ai[:7], 0], DESC.kp)
    np.testing.assert_allclose(model.actuator_biasprm[ai[:7], 2], -np.array(DESC.kv))
    np.testing.assert_allclose(model.actuator_forcerange[ai[:7], 1], DESC.joint_torque_limit)
    np.testing.assert_allclose(model.actuator_ctrlrange[ai[7]], [0.0, 0.08])
    np.testing.assert_allclose(model.actuator_forcerange[ai[7]], [-70.0, 70.0])
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_static_frames_equal_numpy_fk(robot) -> None:  # type: ignore[no-untyped-def]
    model, h = robot
    rng = np.random.default_rng(0)
    for q in rng.uniform(LOWER, UPPER, size=(50, 7)):
        data = _reset(model, h, q)
        frames = kin.fk_frames(q)
        for i, body in enumerate(h.link_bodies):
            np.testing.assert_allclose(data.body(body).xpos, frames[i, :3, 3], atol=1e-12)
            np.testing.assert_allclose(
                data.body(body).xmat.reshape(3, 3), frames[i, :3, :3], atol=1e-12
            )
        np.testing.assert_allclose(data.site(h.flange_site).xpos, frames[7, :3, 3], atol=1e-12)
        np.testing.assert_allclose(
            data.site(h.flange_site).xmat.reshape(3, 3), frames[7, :3, :3], atol=1e-12
        )
        np.testing.assert_allclose(
            data.site(h.tcp_site).xmat.reshape(3, 3), frames[8, :3, :3], atol=1e-12
        )


def test_driven_to_targets_site_equals_fk_and_joints_track(robot) -> None:  # type: ignore[no-untyped-def]
    model, h = robot
    targets = _collision_free_targets(model, h, 6, seed=1)
    data = _reset(model, h)
    errors, gaps = [], []
    for target in targets:
        _hold(model, data, h, target, 0.08, 1.5)
        q = data.qpos[h.qpos_indices(model)]
        pos, quat = kin.fk(q)
        site_quat = quat_from_matrix(data.site(h.tcp_site).xmat.reshape(3, 3))
        gaps.append((np.max(np.abs(data.site(h.tcp_site).xpos - pos)), quat_angle(site_quat, quat)))
        assert gaps[-1][0] < 1e-5 and gaps[-1][1] < 1e-5
        errors.append(np.abs(q - target))
    err = np.array(errors)
    pos_gap, rot_gap = np.max(gaps, axis=0)
    print(f"\nMuJoCo tcp site vs fk(qpos): {pos_gap:.1e} m, {rot_gap:.1e} rad")
    print(
        f"\nMuJoCo steady-state joint error after 1.5 s: max {err.max():.2e} rad, "
        f"mean {err.mean():.2e} rad (per joint max {err.max(0).round(6).tolist()})"
    )
    # dry friction leaves a dead band of frictionloss / kp (≤ 2.5e-4 rad); gravity is compensated
    assert err.max() < 5e-4


def test_joints_never_leave_the_limits(robot) -> None:  # type: ignore[no-untyped-def]
    model, h = robot
    data = _reset(model, h)
    rng = np.random.default_rng(2)
    worst = -np.inf
    for _ in range(6):
        target = rng.choice([-10.0, 10.0], size=7)  # far outside every limit
        lo, hi = _hold(model, data, h, target, 0.08, 1.0)
        worst = max(worst, float(np.max(LOWER - lo)), float(np.max(hi - UPPER)))
        assert np.all(lo >= LOWER) and np.all(hi <= UPPER), (lo - LOWER, UPPER - hi)
    print(f"\nclosest approach to a limit: {-worst:.2e} rad inside")


def test_gripper_width_command(robot) -> None:  # type: ignore[no-untyped-def]
    model, h = robot
    fi = h.finger_qpos_indices(model)
    data = _reset(model, h, width=0.0)
    _hold(model, data, h, DESC.home, 0.08, 0.5)
    np.testing.assert_allclose(data.qpos[fi], [0.04, 0.04], atol=2e-4)
    _hold(model, data, h, DESC.home, 0.0, 0.5)
    np.testing.assert_allclose(data.qpos[fi], [0.0, 0.0], atol=2e-4)
    _hold(model, data, h, DESC.home, 0.05, 0.5)
    np.testing.assert_allclose(data.qpos[fi], [0.025, 0.025], atol=2e-4)
    # the pads' inner faces are the opening: their gap equals the width
    gap = np.linalg.norm(data.geom(h.pad_geoms[0]).xpos - data.geom(h.pad_geoms[1]).xpos)
    assert gap - 2 * DESC.fingers.pad_half_size[1] == pytest.approx(0.05, abs=5e-4)


def test_wrist_sensor_reads_the_hand_weight_at_rest(robot) -> None:  # type: ignore[no-untyped-def]
    model, h = robot
    data = _reset(model, h)
    _hold(model, data, h, DESC.home, 0.08, 0.5)
    force = data.sensor(h.wrist_force).data
    weight = (DESC.hand.mass + 2 * DESC.fingers.mass) * -model.opt.gravity[2]
    assert np.linalg.norm(force) == pytest.approx(weight, rel=1e-3)
    # it is along gravity, expressed in the flange frame
    flange_r = data.site(h.flange_site).xmat.reshape(3, 3)
    world = flange_r @ force
    assert abs(world[2]) == pytest.approx(weight, rel=1e-3)


def test_prefix_builds_two_robots(robot) -> None:  # type: ignore[no-untyped-def]
    spec = mujoco.MjSpec()
    a = add_fp3(spec, prefix="a/")
    b = add_fp3(spec, prefix="b/", base_pos=(1.0, 0.0, 0.0))
    model = spec.compile()
    assert model.nu == 16 and a.tcp_site == "a/tcp" and b.joints[0] == "b/joint1"
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(
        data.site(b.tcp_site).xpos - data.site(a.tcp_site).xpos, [1.0, 0, 0], atol=1e-12
    )
    # MJCF's degree default: the ranges are converted, not misread
    spec_deg = mujoco.MjSpec()
    assert spec_deg.compiler.degree
    add_fp3(spec_deg)
    np.testing.assert_allclose(spec_deg.compile().jnt_range[:7], np.c_[LOWER, UPPER])


def test_pads_grasp_and_lift_a_vial() -> None:
    """A 20 g vial (r 12 mm) on a stand between the pads: close, lift 10 cm, it comes along."""
    spec, h = build_robot_spec(timestep=DT)
    tcp, _ = kin.fk(np.array(DESC.home))
    radius, half_h = 0.012, 0.03
    stand_top = tcp[2] - half_h
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.05, 0.05, stand_top / 2],
        pos=[tcp[0], tcp[1], stand_top / 2],
    )
    vial = spec.worldbody.add_body(name="vial", pos=[tcp[0], tcp[1], stand_top + half_h])
    vial.add_freejoint()
    vial.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[radius, half_h, 0], mass=0.02, condim=4
    )
    model = spec.compile()
    data = _reset(model, h)
    _hold(model, data, h, DESC.home, 0.08, 0.2)
    z0 = data.body("vial").xpos[2]
    _hold(model, data, h, DESC.home, 0.0, 0.4)
    fingers = data.qpos[h.finger_qpos_indices(model)]
    # the pads stop at the glass (soft contact: they sink in by ~1.5 mm each)
    assert 2 * radius - 0.004 < fingers.sum() < 2 * radius
    lift = kin.ik(
        tcp + np.array([0.0, 0.0, 0.1]), kin.fk(np.array(DESC.home))[1], np.array(DESC.home)
    )
    assert lift.success
    for s in np.linspace(0, 1, 50):
        target = np.array(DESC.home) + s * (lift.q - np.array(DESC.home))
        _hold(model, data, h, target, 0.0, 0.02)
    _hold(model, data, h, lift.q, 0.0, 0.5)
    rise = data.body("vial").xpos[2] - z0
    tilt = float(tilt_angle(data.body("vial").xquat))
    print(
        f"\nvial lifted {rise * 1e3:.1f} mm (TCP 100 mm), tilt {np.degrees(tilt):.2f} deg, "
        f"grip width {fingers.sum() * 1e3:.1f} mm"
    )
    assert rise == pytest.approx(0.1, abs=0.005)
    assert tilt < np.radians(2.0)
