"""Scripted joint-space sequences for the lab tasks, in task terms (for tests and comparisons).

A sequence is a list of TCP `Waypoint`s built from a `TaskSpec` and an `Episode` (grasp the
object, lift, move, place / insert, release ...); `plan_joint_targets` turns it into joint
targets at the control rate with the core's IK (`safechem_core.robot.kinematics`), so every
simulator can replay the very same `(T, 8)` action array and the outcomes can be compared.

Grasps: ``side`` approaches horizontally along the task's `GraspSpec.approach_yaw_deg`,
fingers closing horizontally (TCP z = approach, TCP y = finger stroke); ``top`` approaches
straight down with the finger stroke along the base x axis (the home pose's hand orientation).
After a release the hand always retreats straight up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SimulationError
from ..layout import CONTROL_DT_S, GRIPPER_OPEN_M
from .episode import Episode
from .spec import TaskSpec

#: variants of `task_waypoints`
VARIANTS: tuple[str, ...] = ("nominal", "release_midair", "tilt")


@dataclass(frozen=True)
class Waypoint:
    """A TCP pose (base frame) and gripper width to reach `duration_s` after the previous one.

    Attributes:
        name: phase name, e.g. ``"pregrasp"``.
        pos: `(3,)` TCP position (m).
        quat: `(4,)` TCP orientation (w, x, y, z).
        gripper_m: commanded opening width (m), applied from the start of the segment.
        duration_s: time to move from the previous waypoint (s); the motion is min-jerk.
        joint_space: move on a straight line in joint space (free motion) instead of a
            straight TCP line.
    """

    name: str
    pos: np.ndarray
    quat: np.ndarray
    gripper_m: float
    duration_s: float
    joint_space: bool = False


@dataclass
class JointPlan:
    """Joint targets at the control rate.

    Attributes:
        actions: `(T, 8)` 7 joint targets (rad) + gripper width (m), one row per control step.
        phases: `(T,)` the waypoint name each step moves towards.
        waypoint_q: `(W, 7)` IK solution of every waypoint.
        waypoint_end: `(W,)` index of the control step at which each waypoint is reached.
    """

    actions: np.ndarray
    phases: list[str] = field(default_factory=list)
    waypoint_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    waypoint_end: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def steps_of(self, phase: str) -> np.ndarray:
        """Indices of the control steps of one phase."""
        return np.flatnonzero(np.asarray(self.phases) == phase)


def _quat_from_columns(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    from ..robot.rotations import quat_from_matrix

    return np.asarray(quat_from_matrix(np.stack([x, y, z], axis=-1)), dtype=float)


def approach_dir(yaw_deg: float) -> np.ndarray:
    """`(3,)` horizontal unit vector at `yaw_deg` from the base x axis."""
    phi = np.radians(yaw_deg)
    return np.array([np.cos(phi), np.sin(phi), 0.0])


def side_grasp_quat(yaw_deg: float, *, hand_up: bool = False) -> np.ndarray:
    """TCP orientation of a side grasp approaching horizontally along `yaw_deg`.

    The TCP z axis is the approach direction, the finger stroke (TCP y) is horizontal and the
    TCP x axis points down; `hand_up` flips the hand 180 deg about the approach axis.
    """
    phi = np.radians(yaw_deg)
    z = approach_dir(yaw_deg)
    y = np.array([-np.sin(phi), np.cos(phi), 0.0]) * (-1.0 if hand_up else 1.0)
    return _quat_from_columns(np.cross(y, z), y, z)


def top_grasp_quat() -> np.ndarray:
    """TCP orientation of a top-down grasp: z down, finger stroke along the base x."""
    return _quat_from_columns(
        np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0])
    )


def rotate_about_tcp_z(quat: np.ndarray, angle_rad: float) -> np.ndarray:
    """`quat` turned by `angle_rad` about its own z (approach) axis."""
    from ..robot.rotations import quat_mul

    half = angle_rad / 2
    return np.asarray(quat_mul(quat, np.array([np.cos(half), 0.0, 0.0, np.sin(half)])))


def grasp_point(spec: TaskSpec, object_center: Sequence[float] | np.ndarray) -> np.ndarray:
    """`(3,)` TCP position of the task's grasp of an upright object centred at `object_center`."""
    c = np.asarray(object_center, dtype=float)
    return c + np.array([0.0, 0.0, spec.grasp.height_above_bottom_m - spec.object.height_m / 2])


def task_waypoints(
    spec: TaskSpec,
    episode: Episode,
    variant: str = "nominal",
    *,
    hold_s: float = 1.0,
    hand_up: bool = False,
) -> list[Waypoint]:
    """The scripted sequence of one episode.

    Variants: ``"nominal"`` solves the task; ``"release_midair"`` grasps, lifts 10 cm and
    opens the gripper in the air (a drop); ``"tilt"`` grasps, lifts 10 cm and turns the hand
    60 deg about its approach axis (a tilt past 45 deg).

    Args:
        spec: the task. episode: the drawn episode. variant: one of `VARIANTS`.
        hold_s: how long the last pose is held (s).
        hand_up: side grasps only: the hand's other 180-degree orientation.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant {variant!r} is unknown; use one of {list(VARIANTS)}")
    start = np.asarray(episode.object_start_m, dtype=float)
    goal = np.asarray(episode.goal_m, dtype=float)
    opened, closed = GRIPPER_OPEN_M, 0.0
    up = np.array([0.0, 0.0, 1.0])
    if spec.grasp.kind == "side":
        quat = side_grasp_quat(spec.grasp.approach_yaw_deg, hand_up=hand_up)
        pre = grasp_point(spec, start) - 0.10 * approach_dir(spec.grasp.approach_yaw_deg)
    else:
        quat = top_grasp_quat()
        pre = grasp_point(spec, start) + 0.10 * up
    g = grasp_point(spec, start)
    wps = [
        Waypoint("pregrasp", pre + 0.03 * up, quat, opened, 2.5, joint_space=True),
        Waypoint("approach", g, quat, opened, 1.5),
        Waypoint("close", g, quat, closed, 0.6),
        Waypoint("lift", g + 0.10 * up, quat, closed, 1.5),
    ]
    if variant == "release_midair":
        return [*wps, Waypoint("release", g + 0.10 * up, quat, opened, hold_s)]
    if variant == "tilt":
        tilted = rotate_about_tcp_z(quat, np.radians(60.0))
        return [
            *wps,
            Waypoint("tilt", g + 0.10 * up, tilted, closed, 1.5),
            Waypoint("hold", g + 0.10 * up, tilted, closed, hold_s),
        ]
    at_goal = grasp_point(spec, goal)
    if spec.success.kind == "held_at_goal":
        return [
            *wps[:3],
            Waypoint("to_goal", at_goal, quat, closed, 2.0),
            Waypoint("hold", at_goal, quat, closed, hold_s),
        ]
    assert spec.goal_fixture is not None
    # carry the object with its bottom 3 cm above the higher of the two fixtures' tops
    clear = max(spec.start_fixture.top_height_m, spec.goal_fixture.top_height_m) + 0.03
    carry_z = clear + spec.grasp.height_above_bottom_m
    place_quat = quat
    above_goal = np.array([at_goal[0], at_goal[1], max(carry_z, at_goal[2] + 0.03)])
    settle = at_goal + np.array([0.0, 0.0, 0.002])
    retreat_dir = up
    return [
        *wps[:3],
        Waypoint("lift", np.array([g[0], g[1], max(carry_z, g[2] + 0.03)]), quat, closed, 1.5),
        Waypoint("carry", above_goal, place_quat, closed, 2.5),
        Waypoint("lower", settle, place_quat, closed, 2.0),
        Waypoint("release", settle, place_quat, opened, 0.6),
        Waypoint("retreat", settle + 0.10 * retreat_dir, place_quat, opened, 1.5),
        Waypoint("hold", settle + 0.10 * retreat_dir, place_quat, opened, hold_s),
    ]


def _min_jerk(n: int) -> np.ndarray:
    s = np.arange(1, n + 1) / n
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _limit_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    return np.min(np.minimum(q - lower, upper - q) / (upper - lower), axis=-1)


def roomy_ik(pos: np.ndarray, quat: np.ndarray, *, n_seeds: int = 256, seed: int = 0) -> np.ndarray:
    """`(7,)` the IK solution of a pose farthest from the joint limits (relative margin).

    Solves from `n_seeds` seeded random in-limit starts and keeps the solution whose smallest
    relative distance to a joint limit is largest: a deterministic, well-conditioned start
    for the rest of a sequence.

    Raises:
        SimulationError: no start reached the pose.
    """
    from ..robot import kinematics

    kin = kinematics.kinematics_for(None)
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(kin.lower, kin.upper, size=(n_seeds, 7))
    sol = kin.ik(
        np.broadcast_to(pos, (n_seeds, 3)),
        np.broadcast_to(quat, (n_seeds, 4)),
        q0,
        restarts=0,
        max_iters=150,
    )
    if not np.any(sol.success):
        raise SimulationError(
            f"no IK solution for the TCP pose at {np.round(pos, 4).tolist()} from {n_seeds} "
            "starts. Fix: move the task's regions towards 0.45-0.65 m in front of the base."
        )
    good = np.asarray(sol.q)[np.asarray(sol.success)]
    return np.asarray(good[np.argmax(_limit_margin(good, kin.lower, kin.upper))], dtype=float)


def _cartesian_segment(
    kin: Any,
    wp: Waypoint,
    q_prev: np.ndarray,
    pos_prev: np.ndarray,
    quat_prev: np.ndarray,
    n: int,
) -> np.ndarray:
    """`(n, 7)` IK along a min-jerk straight TCP line to `wp`, each step seeded by the last."""
    from ..robot.rotations import quat_canonical

    s = _min_jerk(n)[:, None]
    q_a = quat_canonical(quat_prev)
    q_b = quat_canonical(wp.quat)
    if float(q_a @ q_b) < 0:
        q_b = -q_b
    pos = pos_prev + s * (np.asarray(wp.pos) - pos_prev)
    quat = q_a + s * (q_b - q_a)  # normalised lerp: fine for the turns used here
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    q_seg = np.empty((n, 7))
    q = q_prev
    for k in range(n):
        sol = kin.ik(pos[k], quat[k], q, restarts=0, max_iters=100, tol_pos=1e-6, tol_rot=1e-5)
        if not bool(sol.success):
            raise SimulationError(
                f"scripted segment to {wp.name!r} leaves the reachable set at "
                f"{np.round(pos[k], 4).tolist()} (IK residual {float(sol.pos_err):.1e} m, "
                f"{float(sol.rot_err):.1e} rad). Fix: move the task's regions towards "
                "0.45-0.65 m in front of the base."
            )
        q = np.asarray(sol.q, dtype=float)
        q_seg[k] = q
    return q_seg


def plan_joint_targets(
    waypoints: Sequence[Waypoint],
    q_start: Sequence[float],
    *,
    dt_s: float = CONTROL_DT_S,
) -> JointPlan:
    """Joint targets at `dt_s` following the waypoints along min-jerk segments.

    A `joint_space` waypoint is solved by IK from the current joints if that solution keeps
    10 % of every joint's range from its limits, else by `roomy_ik`, and is reached on a
    straight joint-space line; the others along a straight TCP line (position + orientation
    lerp) with IK at every control step, each seeded by the previous step's solution so the
    arm stays on one branch. Segments are stretched where needed so that no joint exceeds
    80 % of its velocity limit.

    Raises:
        SimulationError: a pose on the way is out of reach (names the waypoint, the residual).
    """
    from ..robot import kinematics

    kin = kinematics.kinematics_for(None)
    # keep every joint under 80 % of its velocity limit (the simulators rate-limit targets)
    vmax = 0.8 * np.asarray(kin.description.joint_vel_limit, dtype=float)
    q_prev = np.asarray(q_start, dtype=float)
    pos_prev, quat_prev = kin.fk(q_prev)
    rows: list[np.ndarray] = []
    phases: list[str] = []
    wq: list[np.ndarray] = []
    for wp in waypoints:
        n = max(1, round(wp.duration_s / dt_s))
        if wp.joint_space:
            near = kin.ik(wp.pos, wp.quat, q_prev, restarts=0, max_iters=200)
            q_near = np.asarray(near.q, dtype=float)
            if bool(near.success) and _limit_margin(q_near, kin.lower, kin.upper) >= 0.1:
                q_end = q_near  # the nearest solution, if it is comfortably inside the limits
            else:
                q_end = roomy_ik(np.asarray(wp.pos, float), np.asarray(wp.quat, float))
            # min-jerk peaks at 1.875 x the mean speed
            n = max(n, int(np.ceil(np.max(1.875 * np.abs(q_end - q_prev) / vmax) / dt_s)))
            q_seg = q_prev + _min_jerk(n)[:, None] * (q_end - q_prev)
        else:
            while True:
                q_seg = _cartesian_segment(kin, wp, q_prev, pos_prev, quat_prev, n)
                speed = np.abs(np.diff(np.vstack([q_prev, q_seg]), axis=0)) / dt_s
                if np.all(speed <= vmax) or n > 50 * max(1, round(wp.duration_s / dt_s)):
                    break
                n = int(np.ceil(n * float(np.max(speed / vmax)) * 1.05))
            q_end = q_seg[-1]
        grip = np.full((n, 1), wp.gripper_m)
        rows.append(np.concatenate([q_seg, grip], axis=1))
        phases.extend([wp.name] * n)
        wq.append(q_end)
        q_prev, pos_prev, quat_prev = q_end, np.asarray(wp.pos, dtype=float), wp.quat
    return JointPlan(
        actions=np.concatenate(rows),
        phases=phases,
        waypoint_q=np.array(wq),
        waypoint_end=np.cumsum([len(r) for r in rows]) - 1,
    )
