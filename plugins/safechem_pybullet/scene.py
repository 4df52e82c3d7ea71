"""Build one env of a task in a PyBullet client: bench, floor, fixtures, glassware, robot.

Everything comes from the task spec and the robot description (the fixture shapes from
`safechem_core.tasks.scenery`, the same records the MuJoCo scene is built from). Fixtures are
static bodies (mass 0) moved with ``resetBasePositionAndOrientation`` at reset; the object is
a dynamic cylinder with the spec's mass and friction.

Friction: PyBullet multiplies the two bodies' coefficients, so the scenery has friction 1 and
an object-scenery contact uses the spec's coefficient (MuJoCo: the object's priority makes its
coefficient win). Object-pad contacts use spec × pad friction (0.9 × 1.2) where MuJoCo uses
the spec's 0.9: PyBullet's grasp has a little more friction reserve.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from safechem_core.errors import require
from safechem_core.robot import RobotDescription
from safechem_core.tasks import FixtureSpec, TaskSpec
from safechem_core.tasks.scenery import RGBA, fixture_primitives

from .robot import PybulletRobot, connect_direct, load_fp3

__all__ = ["PybulletScene", "build_scene"]

#: torsional and rolling friction of the glassware (MuJoCo's friction[1:] of the object)
OBJECT_SPINNING_FRICTION = 0.005
OBJECT_ROLLING_FRICTION = 0.0001
_FLOOR_Z = -0.8


@dataclass
class PybulletScene:
    """One env's client and body ids.

    Attributes:
        client_id: the DIRECT client holding only this env.
        robot: the FP3.
        object_id: the glassware body (its base frame is the cylinder's centre).
        start_fixture_id / goal_fixture_id: fixture bodies (goal: -1 when the task has none).
        table_id: the bench.
        state_id: ``saveState`` snapshot right after building (reset restores it first).
    """

    client_id: int
    robot: PybulletRobot
    object_id: int
    start_fixture_id: int
    goal_fixture_id: int
    table_id: int
    state_id: int


def _static_body(
    p: Any, client: int, parts: Sequence[tuple[str, Sequence[float], Sequence[float], str]]
) -> int:
    """A mass-0 body of boxes / z-cylinders ``(kind, half_size, pos, colour)``."""
    geom = {"box": p.GEOM_BOX, "cylinder": p.GEOM_CYLINDER}
    kinds = [geom[k] for k, *_ in parts]
    half = [list(h) if k != "cylinder" else [0.0, 0.0, 0.0] for k, h, *_ in parts]
    radii = [h[0] if k == "cylinder" else 0.0 for k, h, *_ in parts]
    lengths = [2 * h[1] if k == "cylinder" else 0.0 for k, h, *_ in parts]
    pos = [list(x) for _, _, x, _ in parts]
    rgba = [list(RGBA[c]) for *_, c in parts]
    col = p.createCollisionShapeArray(
        shapeTypes=kinds,
        halfExtents=half,
        radii=radii,
        lengths=lengths,
        collisionFramePositions=pos,
        physicsClientId=client,
    )
    vis = p.createVisualShapeArray(
        shapeTypes=kinds,
        halfExtents=half,
        radii=radii,
        lengths=lengths,
        rgbaColors=rgba,
        visualFramePositions=pos,
        physicsClientId=client,
    )
    body = int(
        p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            physicsClientId=client,
        )
    )
    p.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=client)
    return body


def _fixture(p: Any, client: int, fixture: FixtureSpec) -> int:
    parts = [(q.kind, q.half_size, q.pos, q.colour) for q in fixture_primitives(fixture)]
    return _static_body(p, client, parts)


def build_scene(
    task: TaskSpec,
    description: RobotDescription | None = None,
    *,
    timestep_s: float = 0.001,
    solver_iterations: int = 50,
) -> PybulletScene:
    """A new DIRECT client holding one env of `task`, robot at home, snapshot saved."""
    p = require("pybullet", "pybullet")
    client = connect_direct()
    p.setTimeStep(timestep_s, physicsClientId=client)
    p.setPhysicsEngineParameter(
        numSolverIterations=solver_iterations,
        deterministicOverlappingPairs=1,
        physicsClientId=client,
    )
    t = task.table
    table = _static_body(
        p,
        client,
        [
            (
                "box",
                (t.size_m[0] / 2, t.size_m[1] / 2, t.thickness_m / 2),
                (t.center_m[0], t.center_m[1], -t.thickness_m / 2),
                "table",
            ),
            # the floor (MuJoCo: a 6 m x 6 m plane) as a slab whose top is at _FLOOR_Z
            ("box", (3.0, 3.0, 0.025), (0.0, 0.0, _FLOOR_Z - 0.025), "floor"),
        ],
    )
    robot = load_fp3(client, description)  # after setTimeStep: its servo gains depend on dt
    start = _fixture(p, client, task.start_fixture)
    goal = _fixture(p, client, task.goal_fixture) if task.goal_fixture is not None else -1
    obj = task.object
    col = p.createCollisionShape(
        p.GEOM_CYLINDER, radius=obj.radius_m, height=obj.height_m, physicsClientId=client
    )
    vis = p.createVisualShape(
        p.GEOM_CYLINDER,
        radius=obj.radius_m,
        length=obj.height_m,
        rgbaColor=list(RGBA[obj.kind]),
        physicsClientId=client,
    )
    body = int(
        p.createMultiBody(
            baseMass=obj.mass_kg,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=[0.5, 0.0, 0.5],
            physicsClientId=client,
        )
    )
    p.changeDynamics(
        body,
        -1,
        lateralFriction=obj.friction,
        spinningFriction=OBJECT_SPINNING_FRICTION,
        rollingFriction=OBJECT_ROLLING_FRICTION,
        linearDamping=0.0,
        angularDamping=0.0,
        physicsClientId=client,
    )
    state = int(p.saveState(physicsClientId=client))
    return PybulletScene(
        client_id=client,
        robot=robot,
        object_id=body,
        start_fixture_id=start,
        goal_fixture_id=goal,
        table_id=table,
        state_id=state,
    )
