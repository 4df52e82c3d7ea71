"""What the FSM reads from the privileged state: per-step facts, and the phase at takeover.

`conditions` turns a `TaskState` into boolean / scalar facts of every env (tilt, support,
grasp, ...), once per step, for the monitors and the phases' end conditions; `infer_phase`
judges from them which phase an env that has none yet (a takeover, a reset) is in.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safechem_core.interfaces import TaskState
from safechem_core.robot.rotations import tilt_angle
from safechem_core.tasks import TaskSpec
from safechem_core.tasks.monitor import lowest_point_z, support_top

from . import phases as ph
from .config import FsmConfig


def conditions(
    state: TaskState, spec: TaskSpec, config: FsmConfig, target_pos: np.ndarray
) -> dict[str, np.ndarray]:
    """Boolean / scalar facts of every env, computed once per step (all `(n,)`).

    `target_pos` `(n, 3)` is each env's current TCP waypoint (``tcp_err`` is the distance to it).
    """
    lay = state.layout
    n = state.n_envs
    radius = lay.get("object_radius_m", np.full(n, spec.object.radius_m))
    height = lay.get("object_height_m", np.full(n, spec.object.height_m))
    tilt = tilt_angle(state.object_quat)
    bottom = lowest_point_z(state.object_pos, np.cos(tilt), radius, height)
    top = support_top(spec, state.object_pos[:, :2], lay) if lay else np.zeros(n)
    above = bottom - top
    r_xy = np.linalg.norm(state.object_pos[:, :2], axis=1)
    reachable = (r_xy >= config.reach_min_m) & (r_xy <= config.reach_max_m)
    if "table_extent_m" in lay:
        ext = lay["table_extent_m"]
        x, y = state.object_pos[:, 0], state.object_pos[:, 1]
        reachable &= (x >= ext[:, 0]) & (x <= ext[:, 1]) & (y >= ext[:, 2]) & (y <= ext[:, 3])
    grasped = np.asarray(state.grasped, dtype=bool)
    touching = np.asarray(state.finger_contacts, dtype=bool).any(axis=1)
    speed = np.linalg.norm(state.object_linvel, axis=1)
    resting = (above < 0.006) & (speed < 0.05) & (top > 0.0)
    cond: dict[str, Any] = {
        "tilt_deg": np.degrees(tilt),
        "bottom": bottom,
        "above": above,
        "support": top,
        "reachable": reachable,
        "grasped": grasped,
        "touching": touching,
        "resting": resting,
        "falling": ~grasped & (above > 0.02) & (state.object_linvel[:, 2] < -0.1),
        "tcp_err": np.linalg.norm(state.tcp_pos - target_pos, axis=1),
        "goal_xy": np.linalg.norm(state.object_pos[:, :2] - state.goal_pos[:, :2], axis=1),
    }
    if "seated" in state.extras:
        cond["seated"] = np.asarray(state.extras["seated"], dtype=bool)
    elif "slot_m" in lay:
        slot = lay["slot_m"]
        xy_off = np.linalg.norm(state.object_pos[:, :2] - slot[:, :2], axis=1)
        s = spec.success
        cond["seated"] = (
            (xy_off <= s.seat_xy_tol_m)
            & (np.abs(bottom - slot[:, 2]) <= s.seat_z_tol_m)
            & (tilt < np.radians(s.upright_tol_deg))
        )
    if "slot_m" in lay:
        xy_off = np.linalg.norm(state.object_pos[:, :2] - lay["slot_m"][:, :2], axis=1)
        cond["in_hole"] = (xy_off <= lay["slot_radius_m"]) & (bottom < lay["goal_top_m"])
    return cond


def infer_phase(
    i: int, state: TaskState, spec: TaskSpec, c: dict[str, np.ndarray], config: FsmConfig
) -> tuple[str, str | None]:
    """The phase env `i` is in, judged from the state alone (takeover), and a reason when
    it is unrecoverable."""
    seq = ph.sequence_key(spec)
    tilt, grasped = float(c["tilt_deg"][i]), bool(c["grasped"][i])
    if tilt > config.tipped_deg:
        return "hold", f"object tipped over (tilt {tilt:.0f} deg)"
    if not bool(c["reachable"][i]):
        return "hold", "object out of reach"
    if bool(c["falling"][i]):
        return "hold", "object is falling"
    if seq == "top_seated" and "in_hole" in c and bool(c["in_hole"][i]):
        if grasped:
            return ("release" if bool(c["seated"][i]) else "insert"), None
        if bool(c["seated"][i]):
            return "retreat", None
        return "hold", "vial stuck in the rack, not seated"
    if c["support"][i] <= 0.0 and not grasped:
        return "hold", "object is on the bench"
    near_goal = float(c["goal_xy"][i]) <= spec.success.goal_tol_m
    if seq == "side_placed" and near_goal and bool(c["resting"][i]):
        return ("release" if grasped else "retreat"), None
    if grasped:
        lifted = float(c["above"][i]) > 0.01
        if seq == "side_held":
            dist = float(np.linalg.norm(state.object_pos[i] - state.goal_pos[i]))
            if lifted and dist <= spec.success.goal_tol_m / 2:
                return "hold_goal", None
        return ("transport" if lifted else "lift"), None
    if not bool(c["resting"][i]) and float(c["above"][i]) > 0.006:
        return "hold", "object is neither held nor resting on a support"
    near = float(np.linalg.norm(state.tcp_pos[i] - state.object_pos[i])) < 0.12
    if near or bool(c["touching"][i]):
        return "clear", None
    return "approach", None
