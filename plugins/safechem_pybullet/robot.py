"""Load the FP3 (URDF generated from the description) into a PyBullet client and drive it.

Joint targets go through PyBullet's POSITION_CONTROL motors. That motor is a velocity
constraint: each step it asks for ``v = positionGain · (q* − q) / dt`` (with velocityGain 1),
so the error decays by ``(1 − positionGain)`` per step, a first-order lag of time constant
``dt / positionGain``. The MuJoCo servo ``kp (q* − q) − kv q̇`` with ``kv = kp / 10`` is
overdamped with its slow pole at ``kp / kv``, i.e. a lag of ``kv / kp`` = 0.1 s. So we set
``positionGain = 1 − exp(−dt · kp / kv)`` and the force limit to the torque limit: both engines
follow a target along the same first-order curve. Gravity is compensated as MuJoCo's
``gravcomp`` does it, by lifting each link with its weight (`PybulletRobot.step`), so it does
not use up the motors' torque limits.
What PyBullet's motor lacks is the servo's inertial term (``I q̈ / kp``): while accelerating,
the two engines differ by a few mrad (see tests/pybullet); at rest they agree to ~1e-4 rad.
Pick a PyBullet step that divides the 20 ms control period (4 ms or 2 ms, not 1/240 s), or
the two engines' clocks drift apart.

Use a DIRECT client (`connect_direct`); nothing here opens a window.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safechem_core.errors import SimulationError, require
from safechem_core.robot import RobotDescription, load_description

from .urdf import write_urdf

__all__ = [
    "PAD_CONTACT_DAMPING",
    "PAD_CONTACT_STIFFNESS",
    "PybulletRobot",
    "connect_direct",
    "load_fp3",
    "servo_gains",
]

Array = NDArray[np.float64]

#: finger contact stiffness (N/m) and damping (N·s/m). Bullet's default rigid contact lets a
#: 70 N squeeze of a 20 g vial tunnel ~9 mm into the glass at dt 4 ms; a compliant contact
#: sinks ~1 mm per finger at 70 N, like the MuJoCo pads (~1.5 mm), and grasps reliably.
PAD_CONTACT_STIFFNESS = 5.0e4
PAD_CONTACT_DAMPING = 400.0


def connect_direct() -> int:
    """A new PyBullet client in DIRECT mode (no GUI), gravity −9.81 m/s² along z; its id."""
    p = require("pybullet", "pybullet")
    client = int(p.connect(p.DIRECT))
    p.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
    return client


def servo_gains(
    description: RobotDescription, timestep: float
) -> tuple[Array, Array, float, float]:
    """PyBullet motor gains matching the description's servos at ``timestep`` (s).

    Returns:
        (position gains (7,), velocity gains (7,), gripper position gain, gripper velocity
        gain), each position gain ``dt / τ`` with τ the MuJoCo servo's lag (see module doc).
    """
    kp, kv = np.asarray(description.kp), np.asarray(description.kv)
    # the error shrinks by (1 − gain) per step; exp(−dt/τ) is the continuous lag's decay
    arm = 1.0 - np.exp(-timestep * kp / np.maximum(kv, 1e-12))
    f = description.fingers
    # width servo on w = q_l + q_r against the finger damping: τ = (kv + c/2) / kp
    tau_g = (f.gripper_kv + f.joint_damping / 2.0) / f.gripper_kp
    return arm, np.ones(7), float(1.0 - np.exp(-timestep / tau_g)), 1.0


@dataclass
class PybulletRobot:
    """The FP3 in a PyBullet client: indices and a joint-target interface.

    Attributes:
        client_id: PyBullet client.
        body_id: multibody id.
        joint_indices: (7,) PyBullet joint indices of ``joint1..joint7``.
        finger_indices: (2,) joint indices of ``finger_left``, ``finger_right``.
        tcp_link_index: link index of the ``tcp`` frame (hand orientation).
        flange_link_index: link index of the ``flange`` frame.
        wrist_joint_index: the fixed joint flange→hand carrying the force/torque sensor.
        link_indices: link name -> index, for every link.
        description: what the robot was built from.
    """

    client_id: int
    body_id: int
    joint_indices: NDArray[np.int64]
    finger_indices: NDArray[np.int64]
    tcp_link_index: int
    flange_link_index: int
    wrist_joint_index: int
    link_indices: dict[str, int]
    description: RobotDescription
    position_gains: Array = field(repr=False)
    velocity_gains: Array = field(repr=False)
    gripper_gains: tuple[float, float] = field(repr=False)
    _p: Any = field(repr=False)
    gravity_compensation: bool = True
    _links: list[int] = field(default_factory=list, repr=False)
    _lift: list[list[float]] = field(default_factory=list, repr=False)

    def apply_gravity_compensation(self) -> None:
        """Push each arm link up with its weight at its COM, for the next `stepSimulation` only.

        The counterpart of MuJoCo's body ``gravcomp = 1`` (docs/architecture.md, "Two engines,
        one robot"): gravity no longer eats into the motors' torque limits, so a far target is
        reached in the same time in both engines. PyBullet clears external forces after each
        step: call this before every ``stepSimulation`` (or use `step`). No-op when
        ``gravity_compensation`` is False.
        """
        if not self.gravity_compensation:
            return
        p = self._p
        states = p.getLinkStates(self.body_id, self._links, computeForwardKinematics=True,
                                 physicsClientId=self.client_id)  # fmt: skip
        for link, state, lift in zip(self._links, states, self._lift):
            p.applyExternalForce(self.body_id, link, lift, state[0], p.WORLD_FRAME,
                                 physicsClientId=self.client_id)  # fmt: skip

    def step(self, n_steps: int = 1) -> None:
        """Advance the client ``n_steps`` physics steps, compensating gravity before each."""
        for _ in range(n_steps):
            self.apply_gravity_compensation()
            self._p.stepSimulation(physicsClientId=self.client_id)

    def set_joint_targets(self, q: ArrayLike, width: float) -> None:
        """Command joint targets ``q`` (7,) rad and the opening ``width`` (m, 0..0.08).

        Targets are clamped to the description's command band and width range, as the MuJoCo
        actuators' ctrlrange does.
        """
        d = self.description
        target = np.clip(np.asarray(q, dtype=float), d.command_lower, d.command_upper)
        p = self._p
        # no maxVelocity: MuJoCo's servo has no speed limit either, and parity comes first
        p.setJointMotorControlArray(
            self.body_id,
            self.joint_indices.tolist(),
            p.POSITION_CONTROL,
            targetPositions=target.tolist(),
            targetVelocities=[0.0] * 7,
            forces=list(d.joint_torque_limit),
            positionGains=self.position_gains.tolist(),
            velocityGains=self.velocity_gains.tolist(),
            physicsClientId=self.client_id,
        )
        half = float(np.clip(width, 0.0, d.fingers.max_width)) / 2.0
        p.setJointMotorControlArray(
            self.body_id,
            self.finger_indices.tolist(),
            p.POSITION_CONTROL,
            targetPositions=[half, half],
            targetVelocities=[0.0, 0.0],
            forces=[d.fingers.grasp_force] * 2,
            positionGains=[self.gripper_gains[0]] * 2,
            velocityGains=[self.gripper_gains[1]] * 2,
            physicsClientId=self.client_id,
        )

    def reset(self, q: ArrayLike, width: float) -> None:
        """Teleport to ``q`` (7,) and ``width`` at rest, and hold them as targets."""
        for j, qj in zip(self.joint_indices, np.asarray(q, dtype=float)):
            self._p.resetJointState(self.body_id, int(j), float(qj), 0.0,
                                    physicsClientId=self.client_id)  # fmt: skip
        for j in self.finger_indices:
            self._p.resetJointState(self.body_id, int(j), width / 2.0, 0.0,
                                    physicsClientId=self.client_id)  # fmt: skip
        self.set_joint_targets(q, width)

    def _states(self, indices: NDArray[np.int64]) -> list[Any]:
        return list(
            self._p.getJointStates(self.body_id, indices.tolist(), physicsClientId=self.client_id)
        )

    def joint_positions(self) -> Array:
        """Arm joint angles (7,), rad."""
        return np.array([s[0] for s in self._states(self.joint_indices)])

    def joint_velocities(self) -> Array:
        """Arm joint velocities (7,), rad/s."""
        return np.array([s[1] for s in self._states(self.joint_indices)])

    def finger_positions(self) -> Array:
        """Left and right finger positions (2,), m (the opening width is their sum)."""
        return np.array([s[0] for s in self._states(self.finger_indices)])

    def link_pose(self, link_index: int) -> tuple[Array, Array]:
        """World pose of a link frame (URDF frame, not its COM): pos (3,), quat (w, x, y, z)."""
        state = self._p.getLinkState(self.body_id, link_index, computeForwardKinematics=True,
                                     physicsClientId=self.client_id)  # fmt: skip
        x, y, z, w = state[5]
        return np.array(state[4]), np.array([w, x, y, z])

    def tcp_pose(self) -> tuple[Array, Array]:
        """TCP position (3,) m and orientation (4,) (w, x, y, z) in the world frame."""
        return self.link_pose(self.tcp_link_index)

    def wrist_wrench(self) -> Array:
        """Force (N) and torque (N·m) at the flange→hand joint, (6,), PyBullet's joint frame.

        At rest it reads the weight of the hand and fingers (the compensation lifts the arm
        links only), as MuJoCo's ``wrist_force`` does.
        """
        state = self._p.getJointState(self.body_id, self.wrist_joint_index,
                                      physicsClientId=self.client_id)  # fmt: skip
        return np.array(state[2])


def load_fp3(
    client_id: int,
    description: RobotDescription | None = None,
    base_pos: ArrayLike = (0.0, 0.0, 0.0),
    base_quat: ArrayLike = (1.0, 0.0, 0.0, 0.0),
    *,
    gravity_compensation: bool = True,
) -> PybulletRobot:
    """Generate the URDF, load it (fixed base) into ``client_id`` and set it up.

    The URDF goes to a private temporary directory that is removed after loading. The robot
    starts at the home pose with the gripper open, holding those targets; the pads get the
    description's friction; the fingers are geared together; self-collision is off (as in
    MuJoCo); the wrist joint's force/torque sensor is on.

    Args:
        client_id: a PyBullet client (use `connect_direct`).
        description: robot description; None for the FP3.
        base_pos: base position (m).
        base_quat: base orientation (w, x, y, z).
        gravity_compensation: lift every link by its weight before each step (as MuJoCo's
            ``gravcomp``); takes effect through `PybulletRobot.step` or
            `PybulletRobot.apply_gravity_compensation`, using the client's gravity at load.
    """
    p = require("pybullet", "pybullet")
    d = description if description is not None else load_description()
    body = _load_urdf(p, client_id, d, base_pos, base_quat)
    joints: dict[str, int] = {}
    links: dict[str, int] = {"base": -1}
    for j in range(p.getNumJoints(body, physicsClientId=client_id)):
        info = p.getJointInfo(body, j, physicsClientId=client_id)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    dt = float(p.getPhysicsEngineParameters(physicsClientId=client_id)["fixedTimeStep"])
    arm_kp, arm_kv, grip_kp, grip_kv = servo_gains(d, dt)
    robot = PybulletRobot(
        client_id=client_id,
        body_id=body,
        joint_indices=np.array([joints[f"joint{i}"] for i in range(1, 8)]),
        finger_indices=np.array([joints["finger_left"], joints["finger_right"]]),
        tcp_link_index=links["tcp"],
        flange_link_index=links["flange"],
        wrist_joint_index=joints["wrist"],
        link_indices=links,
        description=d,
        position_gains=arm_kp,
        velocity_gains=arm_kv,
        gripper_gains=(grip_kp, grip_kv),
        _p=p,
        gravity_compensation=gravity_compensation,
    )
    _set_up_gravity_lift(p, robot)
    _set_up_fingers(p, robot)
    p.enableJointForceTorqueSensor(body, robot.wrist_joint_index, True, physicsClientId=client_id)
    robot.reset(d.home, d.fingers.max_width)
    return robot


def _load_urdf(
    p: Any, client_id: int, d: RobotDescription, base_pos: ArrayLike, base_quat: ArrayLike
) -> int:
    """Write `d`'s URDF to a private temporary directory and load it (fixed base); the body."""
    w, x, y, z = (float(v) for v in np.asarray(base_quat, dtype=float))
    with tempfile.TemporaryDirectory(prefix="safechem_urdf_") as tmp:
        path = os.path.join(tmp, f"{d.name}.urdf")
        write_urdf(d, path)
        body = p.loadURDF(
            path,
            basePosition=[float(v) for v in np.asarray(base_pos, dtype=float)],
            baseOrientation=[x, y, z, w],
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client_id,
        )
    if body < 0:
        raise SimulationError(f"PyBullet could not load the URDF generated from {d.name!r}")
    return int(body)


def _set_up_gravity_lift(p: Any, robot: PybulletRobot) -> None:
    """The upward force on each arm link that `PybulletRobot.apply_gravity_compensation`
    applies: its weight under the client's gravity now."""
    client_id, body = robot.client_id, robot.body_id
    params = p.getPhysicsEngineParameters(physicsClientId=client_id)
    gravity = np.array([params[f"gravityAcceleration{axis}"] for axis in "XYZ"])
    # the arm links only: the hand and fingers hang on the wrist joint, so its reaction (the
    # wrist force/torque reading) carries their weight as MuJoCo's wrist_force does (MuJoCo's
    # gravcomp acts in joint space and leaves the body forces alone); the arm motors carry
    # the hand's few N·m, well inside their limits
    for i in range(7):
        link = int(robot.joint_indices[i])
        mass = p.getDynamicsInfo(body, link, physicsClientId=client_id)[0]
        robot._links.append(link)
        robot._lift.append((-mass * gravity).tolist())


def _set_up_fingers(p: Any, robot: PybulletRobot) -> None:
    """Pad friction and a compliant contact on both fingers, geared to equal openings."""
    client_id, body, d = robot.client_id, robot.body_id, robot.description
    # the fingers are one link each in PyBullet: pad friction for the whole finger, and a
    # compliant contact (see PAD_CONTACT_STIFFNESS)
    for link in robot.finger_indices.tolist():
        p.changeDynamics(
            body,
            link,
            lateralFriction=d.fingers.pad_friction[0],
            spinningFriction=d.fingers.pad_friction[1],
            rollingFriction=d.fingers.pad_friction[2],
            contactStiffness=PAD_CONTACT_STIFFNESS,
            contactDamping=PAD_CONTACT_DAMPING,
            physicsClientId=client_id,
        )
    gear = p.createConstraint(
        body,
        int(robot.finger_indices[0]),
        body,
        int(robot.finger_indices[1]),
        jointType=p.JOINT_GEAR,
        jointAxis=[0, 1, 0],
        parentFramePosition=[0, 0, 0],
        childFramePosition=[0, 0, 0],
        physicsClientId=client_id,
    )
    # gear ratio −1 keeps q_left = q_right (both open positive), like MuJoCo's equality
    p.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=d.fingers.grasp_force,
                       physicsClientId=client_id)  # fmt: skip
