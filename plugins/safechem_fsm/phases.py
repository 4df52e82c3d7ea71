"""The phases of each task's state machine and the geometry of their waypoints.

A phase is a named motion (or a wait) with a start condition and an end condition on the
privileged `TaskState`; the engine in `safechem_fsm.fsm` evaluates them. Each task runs one
sequence (`SEQUENCES`); ``clear`` (back off and re-approach) and ``hold`` (stand still, the
state is unrecoverable) can interrupt any of them.

Grasps (paper: chemists prefer side grasps of glassware): ``side`` for lift and pick_place —
fingers closing horizontally, the approach along the table from the base's side of the object,
pitched down by `Style.pitch` so the wrist stays clear of the joint limits at bench height;
``top`` for insertion — straight down, and the vial is carried, aligned and inserted vertically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safechem_core.robot.rotations import matrix_from_quat, quat_from_matrix
from safechem_core.tasks import TaskSpec

#: every phase name, in a fixed order (phase ids index into it)
PHASES: tuple[str, ...] = (
    "infer",  # no phase yet: inferred from the state at the next act
    "approach",  # above the pre-grasp pose, gripper open
    "pregrasp",  # behind the object on the approach line (side grasps)
    "reach",  # fingers around the object
    "grasp",  # close until both fingers touch
    "lift",  # straight up to the carry height
    "transport",  # carry to above the goal (lift: to the goal)
    "lower",  # place: down onto the support; insertion: down to just above the rack
    "insert",  # insertion: vertical descent into the slot
    "release",  # open until no finger touches
    "retreat",  # back away from the placed object
    "hold_goal",  # lift: hold the object at the goal
    "done",  # task finished, stand still
    "clear",  # grasp lost or failed: open, back off, then re-approach
    "hold",  # unrecoverable: stand still (reported with a reason)
)
PHASE_ID: dict[str, int] = {name: i for i, name in enumerate(PHASES)}

#: the nominal sequence of each task
SEQUENCES: dict[str, tuple[str, ...]] = {
    "side_held": ("approach", "pregrasp", "reach", "grasp", "lift", "transport", "hold_goal"),
    "side_placed": (
        "approach", "pregrasp", "reach", "grasp", "lift", "transport", "lower", "release",
        "retreat", "done",
    ),
    "top_seated": (
        "approach", "reach", "grasp", "lift", "transport", "lower", "insert", "release",
        "retreat", "done",
    ),
}  # fmt: skip

#: phases in which the object must stay grasped
CARRYING: frozenset[str] = frozenset({"lift", "transport", "lower", "insert", "hold_goal"})
#: phases whose motion must follow the straight line closely (no noise, slower)
PRECISE: frozenset[str] = frozenset({"reach", "grasp", "lower", "insert", "release"})


def sequence_key(spec: TaskSpec) -> str:
    """The key of `SEQUENCES` a task runs."""
    if spec.grasp.kind == "top":
        return "top_seated"
    return "side_held" if spec.success.kind == "held_at_goal" else "side_placed"


def next_phase(spec: TaskSpec, phase: str) -> str:
    """The phase after `phase` in the task's sequence (the last one repeats)."""
    seq = SEQUENCES[sequence_key(spec)]
    if phase == "clear":
        return seq[0]
    i = seq.index(phase)
    return seq[min(i + 1, len(seq) - 1)]


@dataclass
class Style:
    """How one env's sequence is executed (the demonstrator draws it; the backup's is fixed).

    All arrays are `(n_envs,)`.

    Attributes:
        yaw: approach azimuth offset from the base-to-object line (rad); for top grasps the
            finger-stroke yaw about the vertical.
        pitch: side grasps: downward pitch of the approach axis (rad).
        flip: side grasps: the hand's other 180-degree orientation about the approach axis.
        pre_dist: pre-grasp stand-off along the approach (m).
        pre_height: extra height of the first approach waypoint (m).
        grasp_dz: grasp point offset along the object's axis (m).
        carry_dz: extra carry height (m).
        speed: fraction of the joint velocity limits for free motions (-).
    """

    yaw: np.ndarray
    pitch: np.ndarray
    flip: np.ndarray
    pre_dist: np.ndarray
    pre_height: np.ndarray
    grasp_dz: np.ndarray
    carry_dz: np.ndarray
    speed: np.ndarray

    @classmethod
    def constant(
        cls,
        n: int,
        *,
        pitch_rad: float,
        pre_dist_m: float,
        pre_height_m: float,
        speed: float,
    ) -> Style:
        """The same deterministic style for `n` envs."""
        return cls(
            yaw=np.zeros(n),
            pitch=np.full(n, pitch_rad),
            flip=np.zeros(n, dtype=bool),
            pre_dist=np.full(n, pre_dist_m),
            pre_height=np.full(n, pre_height_m),
            grasp_dz=np.zeros(n),
            carry_dz=np.zeros(n),
            speed=np.full(n, speed),
        )

    def copy_row(self, dst: int, src: Style, row: int) -> None:
        """Set env `dst` of this style to env `row` of `src`."""
        for name in self.__dataclass_fields__:
            getattr(self, name)[dst] = getattr(src, name)[row]


def _frame(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.asarray(quat_from_matrix(np.stack([x, y, z], axis=-1)), dtype=float)


def side_quat(azimuth: float, pitch: float, flip: bool) -> np.ndarray:
    """TCP orientation of a side grasp: approach (TCP z) along `azimuth`, pitched down by
    `pitch`; finger stroke (TCP y) horizontal."""
    z = np.array([np.cos(azimuth) * np.cos(pitch), np.sin(azimuth) * np.cos(pitch), -np.sin(pitch)])
    y = np.array([-np.sin(azimuth), np.cos(azimuth), 0.0]) * (-1.0 if flip else 1.0)
    return _frame(np.cross(y, z), y, z)


def top_quat(yaw: float) -> np.ndarray:
    """TCP orientation of a top grasp: TCP z down, finger stroke along the base x turned by
    `yaw` about the vertical."""
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return _frame(np.cross(y, z), y, z)


def grasp_quat(spec: TaskSpec, obj_xy: np.ndarray, style: Style, i: int) -> np.ndarray:
    """TCP orientation for grasping (or placing) an object at `obj_xy` `(2,)`."""
    if spec.grasp.kind == "top":
        return top_quat(float(style.yaw[i]))
    az = float(np.arctan2(obj_xy[1], obj_xy[0]) + style.yaw[i])
    return side_quat(az, float(style.pitch[i]), bool(style.flip[i]))


def grasp_point(spec: TaskSpec, obj_center: np.ndarray, style: Style, i: int) -> np.ndarray:
    """`(3,)` TCP position of the grasp of an upright object centred at `obj_center`."""
    dz = spec.grasp.height_above_bottom_m - spec.object.height_m / 2 + float(style.grasp_dz[i])
    return np.asarray(obj_center, dtype=float) + np.array([0.0, 0.0, dz])


def approach_axis(quat: np.ndarray) -> np.ndarray:
    """`(3,)` the TCP z axis (the approach direction) of an orientation."""
    return np.asarray(matrix_from_quat(quat))[:, 2]


def upright_correction(tcp_quat: np.ndarray, obj_quat: np.ndarray) -> np.ndarray:
    """TCP orientation that turns a held object upright: the smallest rotation taking the
    object's axis to the vertical, applied to the current TCP orientation."""
    r_tcp = np.asarray(matrix_from_quat(tcp_quat))
    a = np.asarray(matrix_from_quat(obj_quat))[:, 2]
    if a[2] < 0:  # the object's frame is symmetric: use the axis end that points up
        a = -a
    up = np.array([0.0, 0.0, 1.0])
    v = np.cross(a, up)
    s, c = float(np.linalg.norm(v)), float(a @ up)
    if s < 1e-9:
        return np.asarray(quat_from_matrix(r_tcp))
    k = v / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    r_align = np.eye(3) + s * kx + (1 - c) * kx @ kx
    return np.asarray(quat_from_matrix(r_align @ r_tcp))


def turned_about_vertical(quat: np.ndarray, angle_rad: float) -> np.ndarray:
    """`quat` turned by `angle_rad` about the world vertical (the grasp itself unchanged)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    r_z = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(quat_from_matrix(r_z @ np.asarray(matrix_from_quat(quat))))


def tcp_for_object(
    obj_target: np.ndarray, quat_target: np.ndarray, offset_local: np.ndarray
) -> np.ndarray:
    """`(3,)` TCP position that puts the held object's centre at `obj_target`.

    Args:
        obj_target: `(3,)` desired object centre (m). quat_target: TCP orientation there.
        offset_local: `(3,)` object centre in the TCP frame, measured when it was grasped.
    """
    return np.asarray(obj_target) - np.asarray(matrix_from_quat(quat_target)) @ offset_local


def carry_bottom_z(spec: TaskSpec, layout_row: dict[str, float], carry_dz: float) -> float:
    """Height of the object's bottom while it is carried (m): 4 cm over the higher top."""
    tops = [layout_row.get("start_top_m", 0.0)]
    if "goal_top_m" in layout_row:
        tops.append(layout_row["goal_top_m"])
    return float(max(tops) + 0.04 + carry_dz)
