"""Build a task's scene into a `mujoco.MjSpec`: bench, fixtures, glassware, robot, sensors.

One compiled model serves every env of a batch, so everything an episode randomises lives in
`MjData`: fixtures are mocap bodies (their pose is ``data.mocap_pos``) and the object is a
free body (its pose is ``data.qpos``). Collision bits: the scenery (bench, floor, fixtures)
uses ``contype = 1, conaffinity = 2`` so it touches the object (1, 1) and the robot (2, 1)
but not itself; the robot's own bits come from `safechem_mujoco.robot`.

Fixture shapes, colours and cameras come from `safechem_core.tasks.scenery`, shared with
every simulator. The privileged state is read from sensors (``data.sensordata``):
``tcp_pos``, ``tcp_quat``, ``object_pos``, ``object_quat``, ``object_linvel``,
``object_angvel``, ``q1..q7``, ``dq1..dq7``, ``finger_left_pos``, ``finger_right_pos``,
``contact_left`` / ``contact_right`` (contacts found between each pad and the glassware) and
the robot's ``wrist_force`` / ``wrist_torque``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from safechem_core.errors import require
from safechem_core.robot import RobotDescription
from safechem_core.tasks import FixtureSpec, TaskSpec
from safechem_core.tasks.scenery import CAMERA_FOVY_DEG, CAMERAS, RGBA, fixture_primitives

from .config import DEFAULT_TIMESTEP_S
from .robot import Fp3Handles, add_fp3

if TYPE_CHECKING:
    import mujoco

SCENERY_CONTYPE = 1
SCENERY_CONAFFINITY = 2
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
    ("contact_left", 1),
    ("contact_right", 1),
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


def _scenery_geom(body: mujoco.MjsBody, colour: str, **kw: object) -> mujoco.MjsGeom:
    geom = body.add_geom(**kw)
    geom.contype, geom.conaffinity = SCENERY_CONTYPE, SCENERY_CONAFFINITY
    geom.rgba = list(RGBA[colour])
    return geom


def _add_fixture(spec: mujoco.MjSpec, name: str, fixture: FixtureSpec) -> str:
    """A mocap body (frame: the footprint centre on the bench) with the fixture's shapes."""
    mj = require("mujoco", "mujoco")
    kinds = {"box": mj.mjtGeom.mjGEOM_BOX, "cylinder": mj.mjtGeom.mjGEOM_CYLINDER}
    body = spec.worldbody.add_body(name=name, mocap=True)
    for prim in fixture_primitives(fixture):
        _scenery_geom(
            body, prim.colour, type=kinds[prim.kind], size=list(prim.half_size), pos=list(prim.pos)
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


def _add_bench(spec: mujoco.MjSpec, task: TaskSpec) -> None:
    """The table, the floor and two lights."""
    import mujoco as mj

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


def _add_object(spec: mujoco.MjSpec, task: TaskSpec, timestep_s: float) -> None:
    """The glassware: a free cylinder body ``object`` (joint ``object_free``)."""
    import mujoco as mj

    obj = task.object
    body = spec.worldbody.add_body(name="object", pos=[0.5, 0.0, 0.5])
    body.add_freejoint(name="object_free")
    body.add_geom(
        name="object",
        type=mj.mjtGeom.mjGEOM_CYLINDER,
        size=[obj.radius_m, obj.height_m / 2, 0.0],
        mass=obj.mass_kg,
        friction=[obj.friction, 0.005, 0.0001],
        rgba=list(RGBA[obj.kind]),
        # the glassware's contact parameters win over the pads' and the supports' (priority):
        # with MuJoCo's default 20 ms time constant a 20 g vial squeezed with 70 N sinks ~1 cm
        # into the pads and slips; 2 physics steps is the stiffest stable choice
        priority=2,
        condim=4,  # torsional friction: the grasp resists turning about the finger axis
        solref=[2.0 * timestep_s, 1.0],
    )


def _add_state_sensors(spec: mujoco.MjSpec, robot: Fp3Handles) -> None:
    """The sensors of `STATE_SENSORS`, in that order."""
    import mujoco as mj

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
    # number of contacts between each finger pad and the glassware (position stage)
    found = int(mj.mjtConDataField.mjCONDATA_FOUND)
    for side, pad in zip(("left", "right"), robot.pad_geoms):
        spec.add_sensor(
            name=f"contact_{side}",
            type=mj.mjtSensor.mjSENS_CONTACT,
            objtype=mj.mjtObj.mjOBJ_GEOM,
            objname=pad,
            reftype=mj.mjtObj.mjOBJ_GEOM,
            refname="object",
            intprm=[1 << found, 1, 1],  # dataspec: found; reduce: mindist; num: 1
        )


def build_scene(
    task: TaskSpec,
    description: RobotDescription | None = None,
    *,
    timestep_s: float = DEFAULT_TIMESTEP_S,
) -> tuple[mujoco.MjSpec, SceneHandles]:
    """The spec of one env of `task`; fixtures and object sit at their defaults until reset."""
    mj = require("mujoco", "mujoco")
    spec = mj.MjSpec()
    spec.modelname = f"safechem_{task.name}"
    spec.compiler.degree = False
    spec.option.timestep = timestep_s
    spec.option.integrator = mj.mjtIntegrator.mjINT_IMPLICITFAST

    _add_bench(spec, task)
    robot = add_fp3(spec, description)
    start = _add_fixture(spec, "start_fixture", task.start_fixture)
    goal = _add_fixture(spec, "goal_fixture", task.goal_fixture) if task.goal_fixture else None
    _add_object(spec, task, timestep_s)
    for name, (eye, target) in CAMERAS.items():
        spec.worldbody.add_camera(
            name=name, pos=list(eye), quat=_look_at_quat(eye, target), fovy=CAMERA_FOVY_DEG
        )
    _add_state_sensors(spec, robot)
    return spec, SceneHandles(
        robot=robot,
        object_body="object",
        object_geom="object",
        object_joint="object_free",
        start_fixture=start,
        goal_fixture=goal,
        cameras=tuple(CAMERAS),
    )
