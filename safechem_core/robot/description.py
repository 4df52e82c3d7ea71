"""The robot description: one validated record that every simulator builds its robot from.

The data lives in a TOML file (the FP3 default ships inside this package as ``fp3.toml``; the
format is documented in spec/robots/README.md). `load_description` parses and validates it;
the simulator plugins and `safechem_core.robot.kinematics` read only this model, so MuJoCo,
PyBullet and the numpy kinematics cannot drift apart.
"""

from __future__ import annotations

import functools
import math
import sys
from pathlib import Path
from typing import Annotated, Literal

from pydantic import ConfigDict, Field, ValidationError, model_validator

from ..errors import ConfigError
from ..schemas import StrictModel

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - the project targets 3.10+, tomllib arrived in 3.11
    import tomli as tomllib

__all__ = [
    "DEFAULT_DESCRIPTION_PATH",
    "CollisionPrimitive",
    "FingerRecord",
    "InertialRecord",
    "LinkRecord",
    "RobotDescription",
    "load_description",
]

DEFAULT_DESCRIPTION_PATH = Path(__file__).with_name("fp3.toml")

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Vec7 = Annotated[tuple[float, ...], Field(min_length=7, max_length=7)]
PositiveVec3 = Annotated[tuple[float, ...], Field(min_length=3, max_length=3)]


class _Frozen(StrictModel):
    """Immutable (and hashable) records: a cached description cannot be edited by accident."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class CollisionPrimitive(_Frozen):
    """One collision shape in its link's frame (m).

    ``capsule`` / ``cylinder``: ``fromto`` (segment end points, 6) and ``radius``.
    ``box``: ``pos``, optional ``quat`` (w, x, y, z) and ``half_size`` (3).
    ``sphere``: ``pos`` and ``radius``.
    """

    kind: Literal["capsule", "cylinder", "box", "sphere"]
    fromto: tuple[float, float, float, float, float, float] | None = None
    radius: float | None = Field(None, gt=0, description="m")
    pos: Vec3 | None = None
    quat: Quat = (1.0, 0.0, 0.0, 0.0)
    half_size: Vec3 | None = Field(None, description="box half extents, m")

    @model_validator(mode="after")
    def _shape_fields(self) -> CollisionPrimitive:
        need = {
            "capsule": ("fromto", "radius"),
            "cylinder": ("fromto", "radius"),
            "box": ("pos", "half_size"),
            "sphere": ("pos", "radius"),
        }[self.kind]
        missing = [name for name in need if getattr(self, name) is None]
        if missing:
            raise ValueError(f"a {self.kind} needs {', '.join(need)}; missing {missing}")
        if self.fromto is not None:
            a, b = self.fromto[:3], self.fromto[3:]
            if math.dist(a, b) < 1e-9:
                raise ValueError(f"fromto {self.fromto} has zero length: use a sphere")
        if self.half_size is not None and min(self.half_size) <= 0:
            raise ValueError(f"half_size {self.half_size} must be positive")
        return self


class InertialRecord(_Frozen):
    """Mass (kg), centre of mass (m) and principal inertia (kg·m²) with its axes (quat)."""

    mass: float = Field(gt=0, description="kg")
    com: Vec3 = Field(description="centre of mass in the body frame, m")
    inertia: PositiveVec3 = Field(description="principal moments, kg·m²")
    inertia_quat: Quat = Field((1.0, 0.0, 0.0, 0.0), description="principal axes (w, x, y, z)")
    collision: tuple[CollisionPrimitive, ...] = ()

    @model_validator(mode="after")
    def _physical_inertia(self) -> InertialRecord:
        i1, i2, i3 = self.inertia
        if min(self.inertia) <= 0:
            raise ValueError(f"inertia {self.inertia} must be positive")
        # a real body satisfies the triangle inequality (MuJoCo rejects one that does not)
        if i1 + i2 < i3 * (1 - 1e-9) or i1 + i3 < i2 * (1 - 1e-9) or i2 + i3 < i1 * (1 - 1e-9):
            raise ValueError(f"inertia {self.inertia} violates the triangle inequality")
        if abs(math.hypot(*self.inertia_quat) - 1.0) > 1e-4:
            raise ValueError(f"inertia_quat {self.inertia_quat} is not a unit quaternion")
        return self


class LinkRecord(InertialRecord):
    """One arm link: its inertial and its collision primitives (link frame = DH frame)."""

    name: str


class BaseRecord(_Frozen):
    """The fixed base (link 0): collision only, it never moves."""

    collision: tuple[CollisionPrimitive, ...] = ()


class FingerRecord(InertialRecord):
    """Each of the two coupled fingers and the gripper servo driving their opening width."""

    travel: float = Field(gt=0, description="stroke of each finger, m (width = 2 · travel)")
    grasp_force: float = Field(gt=0, description="continuous squeeze force, N")
    pad_half_size: Vec3 = Field(description="fingertip pad half extents in the finger frame, m")
    pad_pos: Vec3 = Field(description="pad centre in the finger frame, m")
    pad_friction: Vec3 = Field(
        description="sliding (-), torsional (m), rolling (m) friction of the pads"
    )
    pad_condim: Literal[1, 3, 4, 6] = 4
    gripper_kp: float = Field(gt=0, description="width servo stiffness, N/m")
    gripper_kv: float = Field(ge=0, description="width servo damping, N·s/m")
    joint_damping: float = Field(ge=0, description="per finger, N·s/m")
    joint_armature: float = Field(ge=0, description="per finger, kg")

    @property
    def max_width(self) -> float:
        """Largest opening width (m), both fingers at their travel."""
        return 2.0 * self.travel


class RobotDescription(_Frozen):
    """A 7-joint arm in modified DH with a parallel two-finger hand (default: Franka FP3).

    Joint ``i`` frame: ``T_i = T_{i-1} · RotX(dh_alpha[i]) · TransX(dh_a[i]) · RotZ(q_i) ·
    TransZ(dh_d[i])``; flange ``= T_7 · TransZ(flange_d)``; hand ``= flange · RotZ(hand_rot_z)``;
    TCP ``= hand · TransZ(tcp_offset)``; finger joints at ``hand · TransZ(finger_offset)``.
    """

    name: str
    dh_a: Vec7 = Field(description="m")
    dh_d: Vec7 = Field(description="m")
    dh_alpha: Vec7 = Field(description="rad")
    flange_d: float = Field(description="flange offset along joint-7 z, m")
    hand_rot_z: float = Field(description="hand rotation about the flange z, rad")
    tcp_offset: float = Field(description="TCP offset along the flange z, m")
    finger_offset: float = Field(description="finger joints along the hand z, m")
    joint_lower: Vec7 = Field(description="rad")
    joint_upper: Vec7 = Field(description="rad")
    joint_vel_limit: Vec7 = Field(description="rad/s")
    joint_torque_limit: Vec7 = Field(description="N·m")
    joint_limit_margin: float = Field(
        0.0, ge=0, le=0.2, description="guard band inside the limits for joint targets, rad"
    )
    home: Vec7 = Field(description="rad")
    kp: Vec7 = Field(description="position-servo stiffness, N·m/rad")
    kv: Vec7 = Field(description="position-servo damping, N·m·s/rad")
    damping: Vec7 = Field(description="joint viscous damping, N·m·s/rad")
    armature: Vec7 = Field(description="reflected rotor inertia, kg·m²")
    frictionloss: Vec7 = Field(description="joint dry friction, N·m")
    base: BaseRecord = BaseRecord()
    links: tuple[LinkRecord, ...] = Field(min_length=7, max_length=7)
    hand: InertialRecord
    fingers: FingerRecord

    @model_validator(mode="after")
    def _consistent(self) -> RobotDescription:
        for i, (lo, hi, h) in enumerate(zip(self.joint_lower, self.joint_upper, self.home)):
            if not lo < hi:
                raise ValueError(f"joint{i + 1}: joint_lower {lo} must be < joint_upper {hi}")
            mg = self.joint_limit_margin
            if not lo + mg <= h <= hi - mg:
                raise ValueError(
                    f"joint{i + 1}: home {h} outside the commandable range "
                    f"[{lo} + {mg}, {hi} - {mg}] (joint limits minus joint_limit_margin)"
                )
        for field in ("joint_vel_limit", "joint_torque_limit", "kp"):
            values = getattr(self, field)
            if min(values) <= 0:
                raise ValueError(f"{field} {values} must be positive")
        for field in ("kv", "damping", "armature", "frictionloss"):
            values = getattr(self, field)
            if min(values) < 0:
                raise ValueError(f"{field} {values} must be >= 0")
        return self

    @property
    def command_lower(self) -> tuple[float, ...]:
        """Lowest joint targets an engine accepts (rad): ``joint_lower + joint_limit_margin``."""
        return tuple(lo + self.joint_limit_margin for lo in self.joint_lower)

    @property
    def command_upper(self) -> tuple[float, ...]:
        """Highest joint targets an engine accepts (rad): ``joint_upper - joint_limit_margin``."""
        return tuple(hi - self.joint_limit_margin for hi in self.joint_upper)


def _read(path: Path) -> RobotDescription:
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ConfigError(
            f"robot description {str(path)!r} does not exist. Fix: pass an existing TOML file "
            f"(format in spec/robots/README.md) or None for the FP3 default."
        ) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"robot description {str(path)!r} is not valid TOML: {exc}") from exc
    try:
        return RobotDescription.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(
            f"robot description {str(path)!r} is invalid: {exc}. Fix the listed fields "
            f"(format in spec/robots/README.md)."
        ) from exc


@functools.lru_cache(maxsize=8)
def _cached(path: Path, mtime_ns: int) -> RobotDescription:
    del mtime_ns  # part of the cache key only: an edited file is re-read
    return _read(path)


def load_description(path: str | Path | None = None) -> RobotDescription:
    """Load and validate a robot description (cached; the default is the FP3 in this package).

    Args:
        path: a TOML file in the format of spec/robots/README.md, or None for the FP3.

    Raises:
        ConfigError: the file is missing, not TOML, or fails validation (message names fields).
    """
    p = Path(path).resolve() if path is not None else DEFAULT_DESCRIPTION_PATH
    try:
        mtime = p.stat().st_mtime_ns
    except FileNotFoundError:
        return _read(p)  # raises the ConfigError with the fix
    return _cached(p, mtime)
