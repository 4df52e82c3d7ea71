"""Joint paths to a waypoint that keep clear of the object and of posture switches.

The joint-space swing to a waypoint is fine from most postures; near the object, or where the
IK switched arm posture, the arm instead follows the straight TCP line (`line_ik`), rises
first (`approach_path`), or passes a high via point (`via_if_low`). Each returns the via
points (joints) of the motion, for `trajectory.start_motion`.
"""

from __future__ import annotations

import numpy as np

from safechem_core.interfaces import TaskState
from safechem_core.robot import kinematics

from .ik import CasadiIK
from .state import PATH_K
from .trajectory import min_jerk

#: largest joint change between neighbouring waypoints (rad): beyond it the IK switched arm
#: posture and the straight approach would become a swing
JUMP_RAD = 0.8
#: the first approach waypoint stays this far above the object's top (m), so the swing from
#: wherever the arm is does not sweep through it
CLEAR_ABOVE_M = 0.10


def approach_path(
    ik: CasadiIK,
    i: int,
    q_cmd: np.ndarray,
    pos: np.ndarray,
    quat: np.ndarray,
    q_goal: np.ndarray,
    state: TaskState,
) -> list[np.ndarray]:
    """Via points (joints) of the swing to the first approach waypoint.

    A hand that is low and close to the object (a takeover mid-task) first rises
    vertically to the waypoint's height, then follows the straight TCP line there; from
    elsewhere the joint-space swing gets a high via point only if it would pass low near
    the object (`via_if_low`). `q_cmd` `(7,)` is env `i`'s commanded joints.
    """
    obj, tcp = state.object_pos[i], state.tcp_pos[i]
    height = state.layout.get("object_height_m")
    top = float(obj[2]) + 0.5 * (float(height[i]) if height is not None else 0.06)
    near = float(np.linalg.norm(tcp[:2] - obj[:2])) < 0.25
    if not (near and float(tcp[2]) < top + 0.15):
        return via_if_low(ik, i, q_cmd, pos, quat, q_goal, state)
    vias: list[np.ndarray] = []
    start, seed = tcp.copy(), q_cmd.copy()
    if float(tcp[2]) < float(pos[2]) - 0.01:
        # rise to the approach height first (>= the object's top + CLEAR_ABOVE_M): the
        # open fingers reach well beyond the TCP
        start[2] = float(pos[2])
        sol = ik.solve(start, state.tcp_quat[i], seed, restart=False)
        if sol.success and np.max(np.abs(sol.q - seed)) < JUMP_RAD:
            vias.append(sol.q)
            seed = sol.q
        else:
            start = tcp.copy()
    line = line_ik(ik, i, q_cmd, pos, quat, state, start=start, seed=seed)
    if line is None or np.max(np.abs(line[-1] - q_goal)) > JUMP_RAD / 2:
        return vias + via_if_low(ik, i, q_cmd, pos, quat, q_goal, state)
    return vias + line[:-1]


def line_ik(
    ik: CasadiIK,
    i: int,
    q_cmd: np.ndarray,
    pos: np.ndarray,
    quat: np.ndarray,
    state: TaskState,
    *,
    start: np.ndarray | None = None,
    seed: np.ndarray | None = None,
) -> list[np.ndarray] | None:
    """Joints along the straight line from the current TCP pose (or `start`, reached at
    `seed`; default `q_cmd` `(7,)`) to (`pos`, `quat`), `PATH_K` points, each IK seeded by
    the previous; None when a step still jumps."""
    p0 = state.tcp_pos[i] if start is None else start
    q0 = state.tcp_quat[i]
    q1 = np.asarray(quat, dtype=float)
    if float(q0 @ q1) < 0.0:
        q1 = -q1
    out: list[np.ndarray] = []
    seed = q_cmd.copy() if seed is None else seed.copy()
    for s in np.linspace(0.0, 1.0, PATH_K + 1)[1:]:
        quat_s = (1.0 - s) * q0 + s * q1
        sol = ik.solve(p0 + s * (pos - p0), quat_s / np.linalg.norm(quat_s), seed, restart=False)
        if not sol.success or np.max(np.abs(sol.q - seed)) > JUMP_RAD / 2:
            return None
        out.append(sol.q)
        seed = sol.q
    return out


def via_if_low(
    ik: CasadiIK,
    i: int,
    q_cmd: np.ndarray,
    pos: np.ndarray,
    quat: np.ndarray,
    q_goal: np.ndarray,
    state: TaskState,
) -> list[np.ndarray]:
    """A high via point (joints) when the joint-space swing to `q_goal` would take the
    TCP low near the object (a swing from an arbitrary posture can sweep through it)."""
    s = np.linspace(0.0, 1.0, 9)[1:-1, None]
    path_q = q_cmd + min_jerk(s) * (q_goal - q_cmd)
    path_p, _ = kinematics.fk(path_q)
    obj = state.object_pos[i]
    near = np.linalg.norm(path_p[:, :2] - obj[:2], axis=1) < 0.2
    floor = obj[2] + 0.5 * float(state.layout.get("object_height_m", [0.06] * (i + 1))[i])
    if not np.any(near & (path_p[:, 2] < floor + 0.06)):
        return []
    via = np.array([
        0.5 * (state.tcp_pos[i, 0] + pos[0]),
        0.5 * (state.tcp_pos[i, 1] + pos[1]),
        max(float(state.tcp_pos[i, 2]), float(pos[2])) + 0.05,
    ])  # fmt: skip
    sol = ik.solve(via, quat, q_goal, restart=False)
    return [sol.q] if sol.success else []
