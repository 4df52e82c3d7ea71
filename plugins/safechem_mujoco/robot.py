"""Build the FP3 arm + hand into a `mujoco.MjSpec` from the robot description.

Body frames are the description's modified-DH link frames, so MuJoCo's poses equal
`safechem_core.robot.kinematics` exactly. Names (all prefixed with ``prefix``):

* joints ``joint1..joint7`` (hinge), ``finger_left`` / ``finger_right`` (slide, 0..travel m),
  kept equal by the equality ``finger_coupling``;
* actuators ``act1..act7`` (position servos, ctrl = joint target in rad, clamped to the
  description's command band, the limits minus ``joint_limit_margin``; force limited to the
  torque limits) and ``act_gripper`` (position servo on the tendon
  ``gripper_width`` = left + right finger, ctrl = opening width in m, 0..2·travel, force limited
  to the grasp force);
* sites ``tcp`` (hand orientation), ``flange`` (flange orientation, on the hand body);
  sensors ``wrist_force`` / ``wrist_torque`` at ``flange`` (what the hand exerts on link 7, in
  the flange frame);
* bodies ``base``, ``link1..link7``, ``hand``, ``finger_left_body`` / ``finger_right_body``;
  pad geoms ``pad_left`` / ``pad_right``.

Pads use a contact time constant of 2 physics steps (set ``spec.option.timestep`` before
calling `add_fp3`). Every moving body has ``gravcomp = 1`` (docs/architecture.md, "Two
engines, one robot": holding joint targets must mean the same pose in every engine). Robot geoms
use ``contype = 2, conaffinity = 1``: they collide with anything of the default
``contype = conaffinity = 1`` (floor, lab objects) but never with each other. The position
servos need an implicit integrator: `add_fp3` sets ``implicitfast`` unless the spec already
uses an implicit one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from safechem_core.errors import require
from safechem_core.robot import (
    CollisionPrimitive,
    InertialRecord,
    RobotDescription,
    load_description,
)

from .config import DEFAULT_TIMESTEP_S

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "LIMIT_SOLIMP",
    "LIMIT_SOLREF",
    "ROBOT_CONAFFINITY",
    "ROBOT_CONTYPE",
    "Fp3Handles",
    "add_fp3",
    "build_robot_model",
    "build_robot_spec",
]

#: collision bits of every robot geom (see the module docstring)
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1
#: joint-limit constraint (time constant s, damping ratio): stiffer than MuJoCo's 0.02 s default
#: so a joint driven into its stop at full torque stays inside the limit; 0.005 s is still
#: 5 steps at the default dt = 1 ms, 2.5 at 2 ms (MuJoCo wants >= 2 steps)
LIMIT_SOLREF = (0.005, 1.0)
#: joint-limit impedance near 1 (MuJoCo's default 0.9-0.95): when the arm is wedged against the
#: bench by saturated servos, the limit wins over the contact instead of sharing the violation
LIMIT_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
_RGBA_ARM = (0.92, 0.92, 0.95, 1.0)
_RGBA_HAND = (0.25, 0.25, 0.28, 1.0)
_RGBA_PAD = (0.1, 0.1, 0.1, 1.0)


@dataclass(frozen=True)
class Fp3Handles:
    """Names of everything `add_fp3` created (look ids up with ``model.joint(name).id`` etc.)."""

    prefix: str
    base_body: str
    link_bodies: tuple[str, ...]
    hand_body: str
    finger_bodies: tuple[str, str]
    joints: tuple[str, ...]
    finger_joints: tuple[str, str]
    actuators: tuple[str, ...]
    gripper_actuator: str
    gripper_tendon: str
    finger_equality: str
    tcp_site: str
    flange_site: str
    wrist_force: str
    wrist_torque: str
    pad_geoms: tuple[str, str]

    def qpos_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """qpos addresses of ``joint1..joint7`` in ``model``, shape (7,)."""
        return np.array([model.joint(name).qposadr[0] for name in self.joints])

    def qvel_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """qvel addresses of ``joint1..joint7`` in ``model``, shape (7,)."""
        return np.array([model.joint(name).dofadr[0] for name in self.joints])

    def finger_qpos_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """qpos addresses of the left and right finger joints, shape (2,)."""
        return np.array([model.joint(name).qposadr[0] for name in self.finger_joints])

    def actuator_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """ctrl indices of ``act1..act7`` then ``act_gripper``, shape (8,)."""
        names = (*self.actuators, self.gripper_actuator)
        return np.array([model.actuator(name).id for name in names])


def _quat_rot_x(alpha: float) -> list[float]:
    return [float(np.cos(alpha / 2)), float(np.sin(alpha / 2)), 0.0, 0.0]


def _quat_rot_z(angle: float) -> list[float]:
    return [float(np.cos(angle / 2)), 0.0, 0.0, float(np.sin(angle / 2))]


def _add_geoms(
    body: mujoco.MjsBody,
    prims: Sequence[CollisionPrimitive],
    rgba: Sequence[float],
) -> None:
    import mujoco

    kinds = {
        "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
        "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
        "box": mujoco.mjtGeom.mjGEOM_BOX,
        "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    }
    for prim in prims:
        geom = body.add_geom()
        geom.type = kinds[prim.kind]
        geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        geom.rgba = list(rgba)
        if prim.fromto is not None:
            geom.fromto = list(prim.fromto)
            geom.size = [prim.radius or 0.0, 0.0, 0.0]
            continue
        geom.pos = list(prim.pos or (0.0, 0.0, 0.0))
        geom.quat = list(prim.quat)
        if prim.half_size is not None:
            geom.size = list(prim.half_size)
        else:
            geom.size = [prim.radius or 0.0, 0.0, 0.0]


def _set_inertial(body: mujoco.MjsBody, rec: InertialRecord) -> None:
    body.explicitinertial = True
    body.mass = rec.mass
    body.ipos = list(rec.com)
    body.iquat = list(rec.inertia_quat)
    body.inertia = list(rec.inertia)
    body.gravcomp = 1.0


def add_fp3(
    spec: mujoco.MjSpec,
    description: RobotDescription | None = None,
    *,
    prefix: str = "",
    base_pos: Sequence[float] = (0.0, 0.0, 0.0),
    base_quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
) -> Fp3Handles:
    """Add the arm + hand as a child of ``spec.worldbody``; returns the names created.

    Args:
        spec: the spec to extend (its integrator becomes ``implicitfast`` if it was explicit).
        description: robot description; None for the FP3 default.
        prefix: prepended to every name, so several robots can share a spec.
        base_pos: base position in the world (m).
        base_quat: base orientation in the world (w, x, y, z).

    Returns:
        `Fp3Handles` naming the joints, actuators, sites, sensors, bodies and pad geoms.
    """
    mujoco = require("mujoco", "mujoco")
    d = description if description is not None else load_description()
    p = prefix
    if spec.option.integrator == mujoco.mjtIntegrator.mjINT_EULER:
        # the kv = kp / 10 servos are far too stiff for explicit damping at dt ~ 2 ms
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    base = spec.worldbody.add_body(name=f"{p}base", pos=list(base_pos), quat=list(base_quat))
    _add_geoms(base, d.base.collision, _RGBA_ARM)
    joints, actuators, links, link7 = _add_arm(spec, d, base, p)
    hand = link7.add_body(
        name=f"{p}hand", pos=[0.0, 0.0, d.flange_d], quat=_quat_rot_z(d.hand_rot_z)
    )
    _set_inertial(hand, d.hand)
    _add_geoms(hand, d.hand.collision, _RGBA_HAND)
    flange = hand.add_site(name=f"{p}flange", quat=_quat_rot_z(-d.hand_rot_z), size=[0.01] * 3)
    tcp = hand.add_site(name=f"{p}tcp", pos=[0.0, 0.0, d.tcp_offset], size=[0.005] * 3)
    finger_bodies, finger_joints, pads = _add_fingers(spec, d, hand, p)
    tendon, eq, grip = _add_gripper_drive(spec, d, finger_joints, p)
    _add_wrist_sensors(spec, flange.name, p)

    return Fp3Handles(
        prefix=p,
        base_body=base.name,
        link_bodies=tuple(links),
        hand_body=hand.name,
        finger_bodies=(finger_bodies[0], finger_bodies[1]),
        joints=tuple(joints),
        finger_joints=(finger_joints[0], finger_joints[1]),
        actuators=tuple(actuators),
        gripper_actuator=grip,
        gripper_tendon=tendon,
        finger_equality=eq,
        tcp_site=tcp.name,
        flange_site=flange.name,
        wrist_force=f"{p}wrist_force",
        wrist_torque=f"{p}wrist_torque",
        pad_geoms=(pads[0], pads[1]),
    )


def _add_arm(
    spec: mujoco.MjSpec, d: RobotDescription, base: mujoco.MjsBody, p: str
) -> tuple[list[str], list[str], list[str], mujoco.MjsBody]:
    """Links 1-7 on `base`, each with its hinge and position servo (the DH frames at q = 0).

    Returns the joint, actuator and link body names, and link 7's body.
    """
    import mujoco

    # joint ranges are in the spec's angle unit (MJCF's default is degrees)
    angle = 180.0 / np.pi if spec.compiler.degree else 1.0
    joints, actuators, links = [], [], []
    parent = base
    for i in range(7):
        alpha, a, dd = d.dh_alpha[i], d.dh_a[i], d.dh_d[i]
        # body frame at q = 0: RotX(alpha)·TransX(a)·TransZ(d) of the parent frame
        body = parent.add_body(
            name=f"{p}link{i + 1}",
            pos=[a, -np.sin(alpha) * dd, np.cos(alpha) * dd],
            quat=_quat_rot_x(alpha),
        )
        _set_inertial(body, d.links[i])
        _add_geoms(body, d.links[i].collision, _RGBA_ARM)
        name = f"{p}joint{i + 1}"
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0.0, 0.0, 1.0],
            range=[d.joint_lower[i] * angle, d.joint_upper[i] * angle],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=d.armature[i],
            damping=d.damping[i],
            frictionloss=d.frictionloss[i],
            # the limit pushes back from the edge of the command band (see fp3.toml)
            margin=d.joint_limit_margin * angle,
            solref_limit=list(LIMIT_SOLREF),
            solimp_limit=list(LIMIT_SOLIMP),
        )
        act = spec.add_actuator(
            name=f"{p}act{i + 1}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        act.set_to_position(kp=d.kp[i], kv=d.kv[i])
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [d.command_lower[i], d.command_upper[i]]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-d.joint_torque_limit[i], d.joint_torque_limit[i]]
        joints.append(name)
        actuators.append(act.name)
        links.append(body.name)
        parent = body
    return joints, actuators, links, parent


def _add_fingers(
    spec: mujoco.MjSpec, d: RobotDescription, hand: mujoco.MjsBody, p: str
) -> tuple[list[str], list[str], list[str]]:
    """The two fingers on `hand`, a body, a slide joint and a pad geom each; their names
    (bodies, joints, pads)."""
    import mujoco

    f = d.fingers
    finger_bodies, finger_joints, pads = [], [], []
    for side, quat in (("left", [1.0, 0.0, 0.0, 0.0]), ("right", _quat_rot_z(np.pi))):
        # the right finger is the left one turned π about the hand z: same geometry, and its
        # +y slide axis points the other way
        fb = hand.add_body(
            name=f"{p}finger_{side}_body", pos=[0.0, 0.0, d.finger_offset], quat=quat
        )
        _set_inertial(fb, f)
        _add_geoms(fb, f.collision, _RGBA_HAND)
        fb.add_joint(
            name=f"{p}finger_{side}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0.0, 1.0, 0.0],
            range=[0.0, f.travel],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=f.joint_damping,
            armature=f.joint_armature,
        )
        pad = fb.add_geom(
            name=f"{p}pad_{side}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(f.pad_half_size),
            pos=list(f.pad_pos),
            friction=list(f.pad_friction),
            condim=f.pad_condim,
            priority=1,  # the pad's friction and condim win over the touched object's
            # contact as stiff as the step allows (2 steps): with MuJoCo's default 20 ms a
            # 70 N squeeze sinks the pads ~9 mm into a vial, with 2 steps ~1.5 mm
            solref=[2.0 * spec.option.timestep, 1.0],
            rgba=list(_RGBA_PAD),
        )
        pad.contype, pad.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        finger_bodies.append(fb.name)
        finger_joints.append(f"{p}finger_{side}")
        pads.append(pad.name)
    return finger_bodies, finger_joints, pads


def _add_gripper_drive(
    spec: mujoco.MjSpec, d: RobotDescription, finger_joints: list[str], p: str
) -> tuple[str, str, str]:
    """The width tendon, the equality that keeps the fingers equal and the gripper servo;
    their names (tendon, equality, actuator)."""
    import mujoco

    f = d.fingers
    tendon = spec.add_tendon(name=f"{p}gripper_width")
    for jname in finger_joints:
        tendon.wrap_joint(jname, 1.0)
    eq = spec.add_equality(
        name=f"{p}finger_coupling",
        type=mujoco.mjtEq.mjEQ_JOINT,
        name1=finger_joints[0],
        name2=finger_joints[1],
    )
    eq.data = [0.0, 1.0, 0.0, 0.0, 0.0] + [0.0] * (len(eq.data) - 5)  # q_left = q_right
    grip = spec.add_actuator(
        name=f"{p}act_gripper", target=tendon.name, trntype=mujoco.mjtTrn.mjTRN_TENDON
    )
    grip.set_to_position(kp=f.gripper_kp, kv=f.gripper_kv)
    grip.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip.ctrlrange = [0.0, f.max_width]
    grip.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip.forcerange = [-f.grasp_force, f.grasp_force]
    return tendon.name, eq.name, grip.name


def _add_wrist_sensors(spec: mujoco.MjSpec, flange_site: str, p: str) -> None:
    """Force and torque sensors at the flange site (what the hand exerts on link 7)."""
    import mujoco

    for kind, sensor_type in (
        ("force", mujoco.mjtSensor.mjSENS_FORCE),
        ("torque", mujoco.mjtSensor.mjSENS_TORQUE),
    ):
        spec.add_sensor(
            name=f"{p}wrist_{kind}",
            type=sensor_type,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=flange_site,
        )


def build_robot_spec(
    description: RobotDescription | None = None, timestep: float = DEFAULT_TIMESTEP_S
) -> tuple[mujoco.MjSpec, Fp3Handles]:
    """A spec holding a floor plane and the robot at the origin, plus the robot's names."""
    mujoco = require("mujoco", "mujoco")
    spec = mujoco.MjSpec()
    spec.modelname = "fp3"
    spec.compiler.degree = False
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.05])
    handles = add_fp3(spec, description)
    return spec, handles


def build_robot_model(
    description: RobotDescription | None = None, timestep: float = DEFAULT_TIMESTEP_S
) -> mujoco.MjModel:
    """Compiled model of the robot on a floor (for tests and benches); timestep in s."""
    spec, _ = build_robot_spec(description, timestep)
    return spec.compile()
