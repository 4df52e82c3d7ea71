"""Build a task's scene into a `mujoco.MjSpec`: bench, fixtures, glassware, robot, sensors.

One compiled model serves every env of a batch, so everything an episode randomises lives in
`MjData`: fixtures are mocap bodies (their pose is ``data.mocap_pos``) and the object is a
free body (its pose is ``data.qpos``). Collision bits: the scenery (bench, floor, fixtures)
uses ``contype = 1, conaffinity = 2`` so it touches the object (1, 1) and the robot (2, 1)
but not itself; the robot's own bits come from `safechem_mujoco.robot`.

The privileged state is read from sensors (one ``data.sensordata`` copy per env per step):
``tcp_pos``, ``tcp_quat``, ``object_pos``, ``object_quat``, ``object_linvel``,
``object_angvel``, ``q1..q7``, ``dq1..dq7``, ``finger_left_pos``, ``finger_right_pos`` and the
robot's ``wrist_force`` / ``wrist_torque``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from safechem_core.errors import require
from safechem_core.robot import RobotDescription
from safechem_core.tasks import FixtureSpec, TaskSpec

from .robot import Fp3Handles, add_fp3

if TYPE_CHECKING:
    import mujoco

SCENERY_CONTYPE = 1
SCENERY_CONAFFINITY = 2
_RGBA = {
    "table": (0.55, 0.45, 0.35, 1.0),
    "floor": (0.3, 0.3, 0.32, 1.0),
    "stand": (0.6, 0.62, 0.65, 1.0),
    "balance": (0.85, 0.85, 0.82, 1.0),
    "pan": (0.75, 0.75, 0.78, 1.0),
    "hotplate": (0.9, 0.9, 0.9, 1.0),
    "plate": (0.65, 0.65, 0.68, 1.0),
    "rack": (0.2, 0.45, 0.8, 1.0),
    "vial": (0.7, 0.85, 0.95, 0.6),
    "beaker": (0.75, 0.9, 0.95, 0.6),
}
#: state sensors the scene adds, in sensordata order (name, dimension)
STATE_SENSORS: tuple[tuple[str, int], ...] = (
    ("tcp_pos", 3),
    ("tcp_quat", 4),
    ("object_pos", 3),
    ("object_quat", 4),
    ("object_linvel", 3),
    ("object_angvel", 3),
    *((f"q{i}", 1) for i in range(1, 8)),
    *((f"dq{i}", 1) for i in range(1, 8)),
    ("finger_left_pos", 1),
    ("finger_right_pos", 1),
)


@dataclass(frozen=True)
class SceneHandles:
    """Names in the compiled scene (look ids up with ``model.body(name).id`` etc.)."""

    robot: Fp3Handles
    object_body: str
    object_geom: str
    object_joint: str
    start_fixture: str
    goal_fixture: str | None
    cameras: tuple[str, ...]


def _scenery_geom(body: mujoco.MjsBody, kind: str, **kw: object) -> mujoco.MjsGeom:
    geom = body.add_geom(**kw)
    geom.contype, geom.conaffinity = SCENERY_CONTYPE, SCENERY_CONAFFINITY
    geom.rgba = list(_RGBA[kind])
    return geom


def _add_fixture(spec: mujoco.MjSpec, name: str, fixture: FixtureSpec) -> str:
    """A mocap body whose frame is the footprint centre on the bench (z = 0)."""
    mj = require("mujoco", "mujoco")
    box, cyl = mj.mjtGeom.mjGEOM_BOX, mj.mjtGeom.mjGEOM_CYLINDER
    body = spec.worldbody.add_body(name=name, mocap=True)
    fx, fy = fixture.footprint_m
    top = fixture.top_height_m
    if fixture.kind == "rack":
        assert fixture.slot_radius_m is not None and fixture.slot_pitch_m is not None
        assert fixture.n_slots is not None
        floor = fixture.slot_floor_m
        r, pitch, k = fixture.slot_radius_m, fixture.slot_pitch_m, fixture.n_slots // 2
        wall_h = (top - floor) / 2
        zc = floor + wall_h
        _scenery_geom(
            body, "rack", type=box, size=[fx / 2, fy / 2, floor / 2], pos=[0, 0, floor / 2]
        )
        side = (fx / 2 - r) / 2  # the two long walls on either side of the row of holes
        for sx in (-1.0, 1.0):
            _scenery_geom(
                body, "rack", type=box, size=[side, fy / 2, wall_h], pos=[sx * (r + side), 0, zc]
            )
        # separators between holes, and the two end walls
        edges = [(-fy / 2, -k * pitch - r)]
        edges += [((i - 1) * pitch + r, i * pitch - r) for i in range(-k + 1, k + 1)]
        edges += [(k * pitch + r, fy / 2)]
        for lo, hi in edges:
            _scenery_geom(
                body, "rack", type=box, size=[r, (hi - lo) / 2, wall_h], pos=[0, (lo + hi) / 2, zc]
            )
        return name
    if fixture.plate_radius_m is None:
        _scenery_geom(
            body, fixture.kind, type=box, size=[fx / 2, fy / 2, top / 2], pos=[0, 0, top / 2]
        )
        return name
    plate_t = 0.01  # the pan / top plate: a 10 mm disc on the housing
    _scenery_geom(
        body,
        fixture.kind,
        type=box,
        size=[fx / 2, fy / 2, (top - plate_t) / 2],
        pos=[0, 0, (top - plate_t) / 2],
    )
    disc = "pan" if fixture.kind == "balance" else "plate"
    _scenery_geom(
        body,
        disc,
        type=cyl,
        size=[fixture.plate_radius_m, plate_t / 2, 0],
        pos=[0, 0, top - plate_t / 2],
    )
    return name


def _look_at_quat(eye: Sequence[float], target: Sequence[float]) -> list[float]:
    from safechem_core.robot.rotations import quat_from_matrix

    z = np.asarray(eye, float) - np.asarray(target, float)  # a camera looks along its -z
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return [float(v) for v in quat_from_matrix(np.stack([x, y, z], axis=-1))]


def build_scene(
    task: TaskSpec,
    description: RobotDescription | None = None,
    *,
    timestep_s: float = 0.002,
) -> tuple[mujoco.MjSpec, SceneHandles]:
    """The spec of one env of `task`; fixtures and object sit at their defaults until reset."""
    mj = require("mujoco", "mujoco")
    spec = mj.MjSpec()
    spec.modelname = f"safechem_{task.name}"
    spec.compiler.degree = False
    spec.option.timestep = timestep_s
    spec.option.integrator = mj.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960

    world = spec.worldbody
    t = task.table
    _scenery_geom(
        world,
        "table",
        name="table",
        type=mj.mjtGeom.mjGEOM_BOX,
        size=[t.size_m[0] / 2, t.size_m[1] / 2, t.thickness_m / 2],
        pos=[t.center_m[0], t.center_m[1], -t.thickness_m / 2],
    )
    _scenery_geom(
        world,
        "floor",
        name="floor",
        type=mj.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        pos=[0, 0, -0.8],
    )
    world.add_light(name="key", pos=[0.6, -0.8, 2.0], dir=[-0.2, 0.4, -1.0], castshadow=False)
    world.add_light(name="fill", pos=[-0.5, 0.8, 2.0], dir=[0.4, -0.3, -1.0], castshadow=False)

    robot = add_fp3(spec, description)
    start = _add_fixture(spec, "start_fixture", task.start_fixture)
    goal = _add_fixture(spec, "goal_fixture", task.goal_fixture) if task.goal_fixture else None

    obj = task.object
    body = world.add_body(name="object", pos=[0.5, 0.0, 0.5])
    body.add_freejoint(name="object_free")
    body.add_geom(
        name="object",
        type=mj.mjtGeom.mjGEOM_CYLINDER,
        size=[obj.radius_m, obj.height_m / 2, 0.0],
        mass=obj.mass_kg,
        friction=[obj.friction, 0.005, 0.0001],
        rgba=list(_RGBA[obj.kind]),
        # the glassware's contact parameters win over the pads' and the supports' (priority):
        # with MuJoCo's default 20 ms time constant a 20 g vial squeezed with 70 N sinks ~1 cm
        # into the pads and slips; 2 physics steps is the stiffest stable choice
        priority=2,
        condim=4,  # torsional friction: the grasp resists turning about the finger axis
        solref=[2.0 * timestep_s, 1.0],
    )

    cams = {
        "overview": ([1.55, 0.0, 1.05], [0.4, 0.0, 0.2]),
        "side": ([0.5, -1.45, 0.6], [0.45, 0.0, 0.22]),
    }
    for name, (eye, target) in cams.items():
        world.add_camera(name=name, pos=eye, quat=_look_at_quat(eye, target), fovy=45.0)

    site, bodyobj = mj.mjtObj.mjOBJ_SITE, mj.mjtObj.mjOBJ_BODY
    for name, stype, otype, oname in (
        ("tcp_pos", mj.mjtSensor.mjSENS_FRAMEPOS, site, robot.tcp_site),
        ("tcp_quat", mj.mjtSensor.mjSENS_FRAMEQUAT, site, robot.tcp_site),
        ("object_pos", mj.mjtSensor.mjSENS_FRAMEPOS, bodyobj, "object"),
        ("object_quat", mj.mjtSensor.mjSENS_FRAMEQUAT, bodyobj, "object"),
        ("object_linvel", mj.mjtSensor.mjSENS_FRAMELINVEL, bodyobj, "object"),
        ("object_angvel", mj.mjtSensor.mjSENS_FRAMEANGVEL, bodyobj, "object"),
    ):
        spec.add_sensor(name=name, type=stype, objtype=otype, objname=oname)
    joint = mj.mjtObj.mjOBJ_JOINT
    for prefix, stype in (
        ("q", mj.mjtSensor.mjSENS_JOINTPOS),
        ("dq", mj.mjtSensor.mjSENS_JOINTVEL),
    ):
        for i, jname in enumerate(robot.joints, start=1):
            spec.add_sensor(name=f"{prefix}{i}", type=stype, objtype=joint, objname=jname)
    for side, jname in zip(("left", "right"), robot.finger_joints):
        spec.add_sensor(
            name=f"finger_{side}_pos",
            type=mj.mjtSensor.mjSENS_JOINTPOS,
            objtype=joint,
            objname=jname,
        )
    return spec, SceneHandles(
        robot=robot,
        object_body="object",
        object_geom="object",
        object_joint="object_free",
        start_fixture=start,
        goal_fixture=goal,
        cameras=tuple(cams),
    )
