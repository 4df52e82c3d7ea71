"""The robot description as URDF, generated at run time (never a second hand-kept robot).

Link frames equal the description's DH frames (each joint origin is the q-independent part
``RotX(alpha)·TransX(a)·TransZ(d)`` of its DH row), so PyBullet's link frames equal
`safechem_core.robot.kinematics`. Names match the MuJoCo builder: joints ``joint1..joint7``,
``finger_left`` / ``finger_right``; links ``base``, ``link1..link7``, ``flange``, ``hand``,
``tcp``, ``finger_left_body`` / ``finger_right_body``. ``wrist`` is the fixed joint between
``flange`` and ``hand`` (PyBullet's force/torque sensor goes there).

Collision is primitives only (PyBullet reads URDF ``<capsule>``); inertials are the
description's principal moments with the principal axes as the inertial ``rpy``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from safechem_core.atomic import write_text
from safechem_core.robot import (
    CollisionPrimitive,
    InertialRecord,
    RobotDescription,
    load_description,
)
from safechem_core.robot.rotations import matrix_from_quat, rpy_from_matrix

__all__ = ["LINK_NAMES", "urdf_string", "write_urdf"]

#: every link of the generated URDF, in the order it is written
LINK_NAMES = (
    "base",
    *(f"link{i}" for i in range(1, 8)),
    "flange",
    "hand",
    "tcp",
    "finger_left_body",
    "finger_right_body",
)
# frames without physics of their own (flange, TCP): a negligible inertial, because PyBullet
# gives a link without one a unit mass
_MASSLESS = InertialRecord(mass=1e-6, com=(0.0, 0.0, 0.0), inertia=(1e-9, 1e-9, 1e-9))
_COLOURS = {"arm": "0.92 0.92 0.95 1", "hand": "0.25 0.25 0.28 1", "pad": "0.1 0.1 0.1 1"}


def _f(x: float) -> str:
    return repr(float(x))


def _vec(values: Iterable[float]) -> str:
    return " ".join(_f(v) for v in values)


def _rpy_of_quat(quat: Sequence[float]) -> tuple[float, float, float]:
    r, p, y = rpy_from_matrix(matrix_from_quat(np.asarray(quat, dtype=float)))
    return float(r), float(p), float(y)


def _z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """rpy of a rotation taking the local z axis onto ``direction`` (capsule/cylinder axis)."""
    z = direction / np.linalg.norm(direction)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r, p, yaw = rpy_from_matrix(np.stack([x, y, z], axis=-1))
    return float(r), float(p), float(yaw)


def _shape(prim: CollisionPrimitive) -> tuple[str, tuple[float, ...], tuple[float, ...]]:
    """URDF geometry element, origin xyz and rpy of one primitive."""
    if prim.fromto is not None:
        a, b = np.array(prim.fromto[:3]), np.array(prim.fromto[3:])
        length = float(np.linalg.norm(b - a))
        tag = "capsule" if prim.kind == "capsule" else "cylinder"
        geom = f'<{tag} radius="{_f(prim.radius or 0.0)}" length="{_f(length)}"/>'
        return geom, tuple((a + b) / 2), _z_to(b - a)
    pos = prim.pos or (0.0, 0.0, 0.0)
    if prim.kind == "box":
        size = [2 * h for h in (prim.half_size or (0.0, 0.0, 0.0))]
        return f'<box size="{_vec(size)}"/>', tuple(pos), _rpy_of_quat(prim.quat)
    return f'<sphere radius="{_f(prim.radius or 0.0)}"/>', tuple(pos), (0.0, 0.0, 0.0)


def _link(
    name: str,
    inertial: InertialRecord,
    prims: Sequence[CollisionPrimitive] = (),
    colour: str = "arm",
    extra: Sequence[tuple[CollisionPrimitive, str]] = (),
) -> str:
    """One ``<link>``: inertial, then each primitive as collision + visual of its colour."""
    rpy = _rpy_of_quat(inertial.inertia_quat)
    ixx, iyy, izz = inertial.inertia
    out = [
        f"  <link name={quoteattr(name)}>",
        "    <inertial>",
        f'      <origin xyz="{_vec(inertial.com)}" rpy="{_vec(rpy)}"/>',
        f'      <mass value="{_f(inertial.mass)}"/>',
        f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>',
        "    </inertial>",
    ]
    for prim, colour_of in [*((p, colour) for p in prims), *extra]:
        geom, xyz, prpy = _shape(prim)
        for tag in ("collision", "visual"):
            out += [
                f"    <{tag}>",
                f'      <origin xyz="{_vec(xyz)}" rpy="{_vec(prpy)}"/>',
                f"      <geometry>{geom}</geometry>",
            ]
            if tag == "visual":
                rgba = _COLOURS[colour_of]
                out.append(f'      <material name="{colour_of}"><color rgba="{rgba}"/></material>')
            out.append(f"    </{tag}>")
    out.append("  </link>")
    return "\n".join(out)


def _joint(
    name: str,
    kind: str,
    parent: str,
    child: str,
    xyz: Sequence[float],
    rpy: Sequence[float],
    *,
    axis: Sequence[float] = (0.0, 0.0, 1.0),
    limits: tuple[float, float, float, float] | None = None,
    damping: float = 0.0,
    friction: float = 0.0,
) -> str:
    out = [
        f"  <joint name={quoteattr(name)} type={quoteattr(kind)}>",
        f"    <parent link={quoteattr(parent)}/>",
        f"    <child link={quoteattr(child)}/>",
        f'    <origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>',
    ]
    if kind != "fixed":
        out.append(f'    <axis xyz="{_vec(axis)}"/>')
    if limits is not None:
        lo, hi, effort, vel = limits
        out.append(
            f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(effort)}" '
            f'velocity="{_f(vel)}"/>'
        )
        out.append(f'    <dynamics damping="{_f(damping)}" friction="{_f(friction)}"/>')
    out.append("  </joint>")
    return "\n".join(out)


def urdf_string(description: RobotDescription | None = None) -> str:
    """The robot as a URDF document (str); None: the FP3 description."""
    d = description if description is not None else load_description()
    f = d.fingers
    parts = [
        '<?xml version="1.0"?>',
        f"<!-- generated from the robot description {d.name!r} by safechem_pybullet.urdf;"
        " do not edit -->",
        f"<robot name={quoteattr(d.name)}>",
        _link("base", _MASSLESS, d.base.collision),
    ]
    parent = "base"
    for i in range(7):
        alpha, a, dd = d.dh_alpha[i], d.dh_a[i], d.dh_d[i]
        child = f"link{i + 1}"
        parts.append(_link(child, d.links[i], d.links[i].collision))
        parts.append(
            _joint(
                f"joint{i + 1}",
                "revolute",
                parent,
                child,
                (a, -math.sin(alpha) * dd, math.cos(alpha) * dd),
                (alpha, 0.0, 0.0),
                limits=(
                    d.joint_lower[i],
                    d.joint_upper[i],
                    d.joint_torque_limit[i],
                    d.joint_vel_limit[i],
                ),
                damping=d.damping[i],
                friction=d.frictionloss[i],
            )
        )
        parent = child
    parts += [
        _link("flange", _MASSLESS),
        _joint("flange_joint", "fixed", "link7", "flange", (0, 0, d.flange_d), (0, 0, 0)),
        _link("hand", d.hand, d.hand.collision, "hand"),
        _joint("wrist", "fixed", "flange", "hand", (0, 0, 0), (0, 0, d.hand_rot_z)),
        _link("tcp", _MASSLESS),
        _joint("tcp_joint", "fixed", "hand", "tcp", (0, 0, d.tcp_offset), (0, 0, 0)),
    ]
    pad = CollisionPrimitive(kind="box", pos=f.pad_pos, half_size=f.pad_half_size)
    for side, yaw in (("left", 0.0), ("right", math.pi)):
        # the right finger is the left one turned π about the hand z (as in the MuJoCo model)
        parts.append(_link(f"finger_{side}_body", f, f.collision, "hand", [(pad, "pad")]))
        parts.append(
            _joint(
                f"finger_{side}",
                "prismatic",
                "hand",
                f"finger_{side}_body",
                (0, 0, d.finger_offset),
                (0, 0, yaw),
                axis=(0.0, 1.0, 0.0),
                # URDF wants a speed limit: the terminal speed at full force, OURS
                limits=(0.0, f.travel, f.grasp_force, f.grasp_force / max(f.joint_damping, 1.0)),
                # no damping: PyBullet applies it explicitly, and 50 N·s/m on a 15 g finger at
                # dt 1/240 s diverges; its velocity-constraint motor needs none (MuJoCo does)
                damping=0.0,
            )
        )
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_urdf(description: RobotDescription | None, path: str | os.PathLike[str]) -> None:
    """Write `urdf_string` of the description to ``path`` atomically."""
    write_text(path, urdf_string(description))
