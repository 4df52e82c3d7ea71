"""The PyBullet scene against the task specs and plain mechanics (independent references)."""

from __future__ import annotations

import numpy as np
import pytest

p = pytest.importorskip("pybullet")

import safechem_core  # noqa: E402
from safechem_core.layout import GRIPPER_OPEN_M, JOINT_POS  # noqa: E402
from safechem_core.robot import kinematics, load_description  # noqa: E402
from safechem_core.robot.rotations import matrix_from_quat  # noqa: E402
from safechem_core.tasks import TASK_NAMES, load_task  # noqa: E402

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

DESC = load_description()


def _env(task: str, n_envs: int = 1, **kw):  # type: ignore[no-untyped-def]
    return safechem_core.make_env("pybullet", task, n_envs=n_envs, seed=0, **kw)


def _hold(obs: np.ndarray) -> np.ndarray:
    return np.c_[obs[:, JOINT_POS], np.full(obs.shape[0], GRIPPER_OPEN_M)]


def _height_below(client: int, x: float, y: float) -> float:
    """z of the first surface a vertical ray from 1 m meets at (x, y)."""
    hit = p.rayTest([x, y, 1.0], [x, y, -0.5], physicsClientId=client)[0]
    return float(hit[3][2])


@pytest.mark.parametrize("task", TASK_NAMES)
def test_object_and_fixtures_are_built_from_the_spec(task: str) -> None:
    spec = load_task(task)
    env = _env(task)
    _, info = env.reset(seed=2)
    ep = info["episodes"][0]
    sc = env.scenes[0]  # type: ignore[attr-defined]
    c = sc.client_id
    dyn = p.getDynamicsInfo(sc.object_id, -1, physicsClientId=c)
    assert dyn[0] == pytest.approx(spec.object.mass_kg)
    assert dyn[1] == pytest.approx(spec.object.friction)
    pos, _ = p.getBasePositionAndOrientation(sc.start_fixture_id, physicsClientId=c)
    np.testing.assert_allclose(pos, ep.start_fixture_m, atol=1e-12)
    # the object rests on the start fixture's support surface
    lowest = ep.object_start_m[2] - spec.object.height_m / 2
    assert lowest == pytest.approx(spec.start_fixture.top_height_m, abs=1e-12)
    p.removeBody(sc.object_id, physicsClientId=c)
    sx, sy, _ = ep.start_fixture_m
    top = spec.start_fixture.top_height_m
    assert _height_below(c, sx, sy) == pytest.approx(top, abs=1e-4)
    fx, fy = spec.start_fixture.footprint_m
    edge = _height_below(c, sx + fx / 2 - 0.003, sy + fy / 2 - 0.003)
    if spec.start_fixture.plate_radius_m is None:
        assert edge == pytest.approx(top, abs=1e-4)
    else:  # the corner of the housing, beside the round plate: 10 mm lower
        assert edge == pytest.approx(top - 0.01, abs=1e-4)
    assert _height_below(c, sx + fx / 2 + 0.01, sy) == pytest.approx(0.0, abs=1e-4)  # bench
    gf = spec.goal_fixture
    if gf is not None and gf.kind == "rack":
        assert gf.slot_pitch_m is not None and gf.slot_radius_m is not None
        gx, gy, _ = ep.goal_fixture_m
        for k in range(-(gf.n_slots or 1) // 2 + 1, (gf.n_slots or 1) // 2 + 1):
            hole_y = gy + k * gf.slot_pitch_m
            assert _height_below(c, gx, hole_y) == pytest.approx(gf.slot_floor_m, abs=1e-4)
            wall_y = hole_y + gf.slot_pitch_m / 2  # between two holes (or the end wall)
            assert _height_below(c, gx, wall_y) == pytest.approx(gf.top_height_m, abs=1e-4)
        np.testing.assert_allclose(ep.slot_m, (gx, gy, gf.slot_floor_m), atol=1e-12)
    env.close()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_the_object_rests_still_on_its_fixture(task: str) -> None:
    env = _env(task, n_envs=2)
    obs, _ = env.reset(seed=1)
    start = env.task_state().object_pos
    for _ in range(50):  # 1 s
        obs, _, terminated, _, info = env.step(_hold(obs))
        assert not terminated.any(), info["violation_kind"]
    st = env.task_state()
    drift = float(np.abs(st.object_pos - start).max())
    print(f"\n{task}: resting vial drift over 1 s {drift * 1e3:.3f} mm")
    assert drift < 5e-4
    assert np.all(st.extras["tilt_deg"] < 0.5)
    env.close()


def test_a_released_vial_falls_freely_and_is_a_drop() -> None:
    """Teleport the vial 15 cm above the bench beside the jack: it falls as z0 - g t²/2."""
    env = _env("lift")
    obs, _ = env.reset(seed=0)
    sc = env.scenes[0]  # type: ignore[attr-defined]
    spec = load_task("lift")
    x, y = 0.3, -0.35  # clear of the jack (start region 0.45..0.65 x, -0.1..0.1 y)
    z0 = 0.15
    p.resetBasePositionAndOrientation(sc.object_id, [x, y, z0], [0, 0, 0, 1],
                                      physicsClientId=sc.client_id)  # fmt: skip
    obs, _, _, _, info = env.step(_hold(obs))
    t = env.control_dt_s
    z = env.task_state().object_pos[0, 2]
    assert z == pytest.approx(z0 - 9.81 * t * t / 2, abs=1e-3)
    kinds = []
    for _ in range(25):
        obs, _, _, _, info = env.step(_hold(obs))
        kinds.append(info["violation_kind"][0])
    st = env.task_state()
    # it lands on the bench (upright or toppled, its lowest point at z = 0): a drop
    assert st.extras["height_above_support_m"][0] == pytest.approx(0.0, abs=2e-3)
    assert st.object_pos[0, 2] < spec.object.height_m / 2 + 2e-3
    assert "drop" in kinds
    env.close()


def test_wrist_wrench_at_rest_is_the_hand_weight_in_the_flange_frame() -> None:
    """Reference: the hand + fingers' weight and its moment about the flange, from the
    description's masses and centres of mass and the DH flange pose (fingers at 40 mm)."""
    env = _env("lift")
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs, *_ = env.step(_hold(obs))
    st = env.task_state()
    _, quat = kinematics.flange_pose(st.joint_pos[0])
    g = matrix_from_quat(quat).T @ np.array([0.0, 0.0, -9.81])  # gravity in the flange frame
    c, s = np.cos(DESC.hand_rot_z), np.sin(DESC.hand_rot_z)
    hand_to_flange = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    bodies = [(DESC.hand.mass, hand_to_flange @ np.array(DESC.hand.com))]
    f = DESC.fingers
    for side, q in zip((1.0, -1.0), st.finger_pos[0]):  # the right finger is turned pi
        com = np.array([side * f.com[0], side * (f.com[1] + q), f.com[2] + DESC.finger_offset])
        bodies.append((f.mass, hand_to_flange @ com))
    weight = sum(m * g for m, _ in bodies)
    moment = sum(np.cross(r, m * g) for m, r in bodies)
    # the sensor reads what holds the hand up: minus its weight and minus its moment
    np.testing.assert_allclose(st.wrist_force[0], -weight, atol=0.05)
    np.testing.assert_allclose(st.wrist_torque[0], -moment, atol=2e-3)
    env.close()
