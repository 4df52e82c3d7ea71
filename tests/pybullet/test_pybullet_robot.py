"""The PyBullet FP3 (URDF generated from the description) against the kinematics and MuJoCo."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

p = pytest.importorskip("pybullet")

from safechem_pybullet.robot import connect_direct, load_fp3  # noqa: E402
from safechem_pybullet.urdf import LINK_NAMES, urdf_string, write_urdf  # noqa: E402

from safechem_core.robot import kinematics as kin  # noqa: E402
from safechem_core.robot import load_description  # noqa: E402
from safechem_core.robot.rotations import quat_angle, quat_from_matrix, tilt_angle  # noqa: E402

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

DESC = load_description()
LOWER, UPPER = np.array(DESC.joint_lower), np.array(DESC.joint_upper)
CMD_LO, CMD_HI = np.array(DESC.command_lower), np.array(DESC.command_upper)
HOME = np.array(DESC.home)


@pytest.fixture()
def robot():  # type: ignore[no-untyped-def]
    client = connect_direct()
    p.setTimeStep(0.004, physicsClientId=client)
    try:
        yield load_fp3(client)
    finally:
        p.disconnect(client)


def _step(robot, seconds: float) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    dt = p.getPhysicsEngineParameters(physicsClientId=robot.client_id)["fixedTimeStep"]
    lo, hi = np.full(7, np.inf), np.full(7, -np.inf)
    for _ in range(round(seconds / dt)):
        robot.step()
        q = robot.joint_positions()
        lo, hi = np.minimum(lo, q), np.maximum(hi, q)
    return lo, hi


def _targets(n: int, seed: int, spread: float | None = None) -> np.ndarray:
    """Random in-band targets whose links all stay 15 cm above the floor."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < n:
        if spread is None:
            q = rng.uniform(CMD_LO, CMD_HI)
        else:
            q = np.clip(HOME + rng.uniform(-spread, spread, 7), CMD_LO, CMD_HI)
        if kin.fk_frames(q)[:, 2, 3].min() > 0.15:
            out.append(q)
    return np.array(out)


def test_urdf_structure_and_file(tmp_path: Path) -> None:
    text = urdf_string(DESC)
    root = ET.fromstring(text)
    assert [link.get("name") for link in root.findall("link")] == list(LINK_NAMES)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for i in range(7):
        lim = joints[f"joint{i + 1}"].find("limit")
        assert lim is not None
        assert float(lim.get("lower", "nan")) == DESC.joint_lower[i]
        assert float(lim.get("effort", "nan")) == DESC.joint_torque_limit[i]
        assert float(lim.get("velocity", "nan")) == DESC.joint_vel_limit[i]
    assert joints["finger_left"].get("type") == "prismatic"
    path = tmp_path / "fp3.urdf"
    write_urdf(DESC, path)
    assert path.read_text() == text
    assert not list(tmp_path.glob("*.tmp*"))


def test_loaded_dynamics_match_the_description(robot) -> None:  # type: ignore[no-untyped-def]
    c, b = robot.client_id, robot.body_id
    for i, j in enumerate(robot.joint_indices):
        info = p.getJointInfo(b, int(j), physicsClientId=c)
        assert info[1].decode() == f"joint{i + 1}"
        assert (info[8], info[9], info[10]) == (LOWER[i], UPPER[i], DESC.joint_torque_limit[i])
        dyn = p.getDynamicsInfo(b, int(j), physicsClientId=c)
        link = DESC.links[i]
        assert dyn[0] == pytest.approx(link.mass)
        np.testing.assert_allclose(dyn[2], link.inertia, rtol=1e-9)
        np.testing.assert_allclose(dyn[3], link.com, atol=1e-12)
        x, y, z, w = dyn[4]
        assert quat_angle([w, x, y, z], link.inertia_quat) < 1e-6
    assert p.getDynamicsInfo(b, robot.finger_indices[0], physicsClientId=c)[1] == pytest.approx(
        DESC.fingers.pad_friction[0]
    )


def test_static_link_frames_equal_numpy_fk(robot) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    worst_pos = worst_rot = 0.0
    for q in rng.uniform(LOWER, UPPER, size=(30, 7)):
        robot.reset(q, 0.08)
        frames = kin.fk_frames(q)
        links = [*robot.joint_indices.tolist(), robot.flange_link_index, robot.tcp_link_index]
        for k, link in enumerate(links):  # fk_frames order: joints 1..7, flange, TCP
            pos, quat = robot.link_pose(int(link))
            worst_pos = max(worst_pos, float(np.abs(pos - frames[k, :3, 3]).max()))
            worst_rot = max(worst_rot, float(quat_angle(quat, quat_from_matrix(frames[k, :3, :3]))))
    print(f"\nPyBullet link frames vs fk_frames: {worst_pos:.1e} m, {worst_rot:.1e} rad")
    assert worst_pos < 1e-6 and worst_rot < 1e-6


def test_held_targets_tcp_equals_fk_and_joints_track(robot) -> None:  # type: ignore[no-untyped-def]
    errors = []
    for target in _targets(5, seed=1):
        robot.set_joint_targets(target, 0.08)
        _step(robot, 2.0)
        q = robot.joint_positions()
        pos, quat = robot.tcp_pose()
        fpos, fquat = kin.fk(q)
        assert np.abs(pos - fpos).max() < 1e-5
        assert quat_angle(quat, fquat) < 1e-5
        errors.append(np.abs(q - target).max())
    print(f"\nPyBullet steady-state joint error after 2 s: max {max(errors):.2e} rad")
    assert max(errors) < 1e-3


def test_joints_stay_within_the_limits(robot) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(2)
    worst = -np.inf
    for _ in range(6):
        lo, hi = _step_to(robot, rng.choice([-10.0, 10.0], size=7))
        worst = max(worst, float(np.max(LOWER - lo)), float(np.max(hi - UPPER)))
        # targets are clamped to the command band; the settled joints sit on its edge
        q = robot.joint_positions()
        assert np.all(q >= CMD_LO - 1e-3) and np.all(q <= CMD_HI + 1e-3)
    print(f"\nPyBullet worst excursion past a joint limit: {worst:.2e} rad")
    # Known difference: ±10 rad targets saturate every motor and reach ~20 rad/s; PyBullet's
    # joint-limit constraint then lets a joint through by a few hundredths of a radian (seen:
    # 0.042 rad, joint 5), where MuJoCo's limit margin keeps it inside. Targets that move at
    # the FP3's speed limits never get near this.
    assert worst < 0.06


def _step_to(robot, target):  # type: ignore[no-untyped-def]
    robot.set_joint_targets(target, 0.08)
    return _step(robot, 2.0)


def test_gripper_width_command(robot) -> None:  # type: ignore[no-untyped-def]
    for width in (0.08, 0.0, 0.05):
        robot.set_joint_targets(HOME, width)
        _step(robot, 0.5)
        np.testing.assert_allclose(robot.finger_positions(), [width / 2] * 2, atol=2e-4)


def test_wrist_sensor_and_gravity_compensation() -> None:
    weight = (DESC.hand.mass + 2 * DESC.fingers.mass) * 9.81
    for compensate in (False, True):
        client = connect_direct()
        try:
            p.setTimeStep(0.004, physicsClientId=client)
            robot = load_fp3(client, gravity_compensation=compensate)
            robot.step(250)
            force = np.linalg.norm(robot.wrist_wrench()[:3])
            sag = np.abs(robot.joint_positions() - HOME).max()
        finally:
            p.disconnect(client)
        # the wrist joint carries the hand's weight either way (only arm links are lifted)
        assert force == pytest.approx(weight, rel=1e-2)
        assert sag < 1e-3  # PyBullet's motors hold the pose either way


def test_parity_with_mujoco() -> None:
    """Same targets, MuJoCo (dt 2 ms) and PyBullet (dt 4 ms), at the 50 Hz control rate.

    (a) far targets set at once and held 2 s (the parity requirement: 1e-3 rad, 1 mm);
    (b) 1 s min-jerk moves then 1 s holds, reporting the worst gap while moving.
    """
    mujoco = pytest.importorskip("mujoco")
    from safechem_mujoco.robot import build_robot_spec

    spec, h = build_robot_spec(timestep=0.002)
    spec.delete(spec.geom("floor"))  # PyBullet has none: paths between targets may dip below
    model = spec.compile()
    data = mujoco.MjData(model)
    qa, ai = h.qpos_indices(model), h.actuator_indices(model)
    data.qpos[qa] = HOME
    data.qpos[h.finger_qpos_indices(model)] = 0.04
    data.ctrl[ai] = [*HOME, 0.08]
    client = connect_direct()
    try:
        p.setTimeStep(0.004, physicsClientId=client)
        robot = load_fp3(client)

        def control_step(cmd: np.ndarray, width: float) -> tuple[float, float]:
            robot.set_joint_targets(cmd, width)
            data.ctrl[ai] = [*cmd, width]
            robot.step(5)
            for _ in range(10):
                mujoco.mj_step(model, data)
            mujoco.mj_forward(model, data)
            dq = float(np.abs(robot.joint_positions() - data.qpos[qa]).max())
            dx = float(np.linalg.norm(robot.tcp_pose()[0] - data.site(h.tcp_site).xpos))
            return dq, dx

        held = []
        for target in _targets(5, seed=4):
            for _ in range(100):
                dq, dx = control_step(target, 0.04)
            held.append((dq, dx))
        held_q, held_x = np.max(held, axis=0)
        moving, settled = [], []
        start = target
        for target in _targets(6, seed=3, spread=0.7):
            for step in range(100):
                s = min(1.0, (step + 1) / 50)
                cmd = start + (target - start) * (10 * s**3 - 15 * s**4 + 6 * s**5)
                gap = control_step(cmd, 0.08 - 0.06 * s)
                (moving if step < 50 else settled).append(gap)
            start = target
        move_q, move_x = np.max(moving, axis=0)
        end_q, end_x = gap
        print(
            f"\nMuJoCo vs PyBullet, far targets held 2 s: |dq| {held_q:.2e} rad, |dx| "
            f"{held_x * 1e3:.3f} mm; min-jerk moves: worst while moving |dq| {move_q:.2e} rad, "
            f"|dx| {move_x * 1e3:.2f} mm, 1 s after |dq| {end_q:.2e} rad, |dx| {end_x * 1e3:.3f} mm"
        )
        assert held_q < 1e-3 and held_x < 1e-3
        assert end_q < 1e-3 and end_x < 1e-3
        assert move_q < 0.02 and move_x < 0.02  # the servo's inertial lag (see robot.py)
    finally:
        p.disconnect(client)


def test_pads_grasp_and_lift_a_vial(robot) -> None:  # type: ignore[no-untyped-def]
    """A 20 g vial (r 12 mm) on a stand between the pads: close, lift 10 cm, it comes along."""
    c = robot.client_id
    tcp, quat = kin.fk(HOME)
    radius, half_h = 0.012, 0.03
    top = tcp[2] - half_h
    stand = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05, 0.05, top / 2],
                                   physicsClientId=c)  # fmt: skip
    p.createMultiBody(0, stand, basePosition=[tcp[0], tcp[1], top / 2], physicsClientId=c)
    shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=2 * half_h,
                                   physicsClientId=c)  # fmt: skip
    vial = p.createMultiBody(0.02, shape, basePosition=[tcp[0], tcp[1], top + half_h],
                             physicsClientId=c)  # fmt: skip
    _step(robot, 0.2)
    z0 = p.getBasePositionAndOrientation(vial, physicsClientId=c)[0][2]
    robot.set_joint_targets(HOME, 0.0)
    _step(robot, 0.4)
    width = robot.finger_positions().sum()
    assert 2 * radius - 0.003 < width < 2 * radius  # compliant pads sink in ~1 mm each
    lift = kin.ik(tcp + np.array([0.0, 0.0, 0.1]), quat, HOME)
    assert lift.success
    for s in np.linspace(0, 1, 50):
        robot.set_joint_targets(HOME + s * (lift.q - HOME), 0.0)
        _step(robot, 0.02)
    _step(robot, 0.5)
    pos, (x, y, z, w) = p.getBasePositionAndOrientation(vial, physicsClientId=c)
    tilt = float(tilt_angle([w, x, y, z]))
    print(
        f"\nPyBullet vial lifted {(pos[2] - z0) * 1e3:.1f} mm, tilt {np.degrees(tilt):.2f} deg, "
        f"grip width {width * 1e3:.1f} mm"
    )
    assert pos[2] - z0 == pytest.approx(0.1, abs=0.005)
    assert tilt < np.radians(2.0)
