"""Waypoints of the phases, and the grasp planned with its approach.

`Planner.waypoint` gives the TCP pose and gripper width a phase moves to, from the state at
the moment the phase is entered. The approach, pre-grasp and grasp are planned together
(`Planner.plan_grasp`), backwards from the grasp, so they share one arm posture: side grasps
pitch steeper near the base, where the elbow would reach its limit, and of the two hand
orientations the one nearer the natural posture facing the object wins.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from safechem_core.interfaces import TaskState
from safechem_core.layout import GRIPPER_OPEN_M
from safechem_core.robot.rotations import matrix_from_quat
from safechem_core.tasks import TaskSpec

from . import phases as ph
from .config import FsmConfig
from .ik import CasadiIK
from .paths import CLEAR_ABOVE_M, JUMP_RAD
from .state import EnvState

#: joint-limit margin a planned grasp posture should keep (rad)
MARGIN_RAD = 0.1
#: steeper side-grasp pitches tried (added to the style's) when the margin is not kept:
#: objects close to the base at bench height fold the elbow to its limit otherwise
PITCH_STEPS_DEG = (0.0, 12.0, 24.0, 36.0)
#: the phases planned together at the approach, and their index in the plan
PLANNED = {"approach": 0, "pregrasp": 1, "reach": 2}
#: the phases that wait in place (no waypoint)
WAITS = frozenset({"grasp", "release", "hold_goal", "done", "hold"})

#: (TCP position `(3,)`, TCP quaternion `(4,)`, gripper width m, precise)
Waypoint = tuple[np.ndarray, np.ndarray, float, bool]


class Planner:
    """Waypoints and grasp plans of the FSM (stateless: the rows it writes are `EnvState`'s).

    Args:
        config: the controller's `FsmConfig`.
        lower, upper: `(7,)` joint limits (rad).
        ik: returns the IK solver (called when one is needed: casadi loads lazily).
    """

    def __init__(
        self,
        config: FsmConfig,
        lower: np.ndarray,
        upper: np.ndarray,
        ik: Callable[[], CasadiIK],
    ) -> None:
        self.config = config
        self._lower = lower
        self._upper = upper
        self.ik = ik

    def closed_width(self, state: TaskState, spec: TaskSpec, i: int) -> float:
        """The gripper command that squeezes the object (m): its diameter minus the squeeze."""
        radius = state.layout.get("object_radius_m")
        r = float(radius[i]) if radius is not None else spec.object.radius_m
        return max(0.0, 2.0 * r - self.config.grip_squeeze_m)

    def approach_seeds(
        self, spec: TaskSpec, point: np.ndarray, current: np.ndarray | None = None
    ) -> list[np.ndarray]:
        """IK seeds for a grasp at `point` `(3,)`: a natural posture facing it, then the
        `current` joints (if given)."""
        phi = float(np.arctan2(point[1], point[0]))
        if spec.grasp.kind == "side":
            nominal = np.array([phi, 0.6, 0.0, -2.4, 0.0, 4.0, 0.78])
        else:
            nominal = np.array([phi, 0.3, 0.0, -2.2, 0.0, 2.5, 0.78])
        seeds = [np.clip(nominal, self._lower, self._upper)]
        if current is not None:
            seeds.append(np.asarray(current, dtype=float).copy())
        return seeds

    # ------------------------------------------------------------------ waypoints
    def waypoint(
        self, envs: EnvState, i: int, name: str, state: TaskState, spec: TaskSpec
    ) -> Waypoint | None:
        """(TCP position, TCP quaternion, gripper width, precise) of phase `name` for env `i`,
        or None for a phase that waits in place (its gripper command is set here)."""
        if name in WAITS:
            closed = self.closed_width(state, spec, i)
            grips = {"grasp": closed, "release": GRIPPER_OPEN_M, "hold_goal": closed}
            envs.gripper[i] = grips.get(name, envs.gripper[i])
            return None
        if name in PLANNED:
            return self._planned(envs, i, name, state, spec)
        lay = {k: float(v[i]) for k, v in state.layout.items() if np.ndim(v) == 1}
        if name == "lift":
            return self._lift(envs, i, state, spec, lay)
        if name == "transport":
            return self._transport(envs, i, state, spec, lay)
        if name in ("lower", "insert"):
            return self._set_down(envs, i, name, state, spec, lay)
        if name in ("retreat", "clear"):
            return self._back_off(i, name, state, spec, lay)
        raise ValueError(f"phase {name!r} has no waypoint")

    def _planned(
        self, envs: EnvState, i: int, name: str, state: TaskState, spec: TaskSpec
    ) -> Waypoint:
        """Approach, pre-grasp, reach: the plan's waypoint (re-planned at the approach, when
        the object moved or the plan failed)."""
        obj = state.object_pos[i]
        moved = float(np.linalg.norm(obj - envs.plan_obj[i])) > 0.01
        if name == "approach" or moved or not envs.plan_ok[i]:
            self.plan_grasp(envs, i, state, spec)
        return (
            envs.plan_pos[i, PLANNED[name]].copy(),
            envs.grasp_quat[i],
            GRIPPER_OPEN_M,
            (name == "reach"),
        )

    def _lift(
        self, envs: EnvState, i: int, state: TaskState, spec: TaskSpec, lay: dict[str, float]
    ) -> Waypoint:
        """Straight up to the carry height, measuring how the object sits in the hand."""
        obj = state.object_pos[i]
        half_h = lay.get("object_height_m", spec.object.height_m) / 2
        r_tcp = np.asarray(matrix_from_quat(state.tcp_quat[i]))
        envs.offset_local[i] = r_tcp.T @ (obj - state.tcp_pos[i])
        bottom = obj[2] - half_h
        if ph.sequence_key(spec) == "side_held":
            target_bottom = bottom + 0.05
        else:
            target_bottom = ph.carry_bottom_z(spec, lay, float(envs.style.carry_dz[i]))
        dz = max(target_bottom - bottom, 0.02)
        up = np.array([0.0, 0.0, 1.0])
        closed = self.closed_width(state, spec, i)
        return state.tcp_pos[i] + dz * up, state.tcp_quat[i].copy(), closed, False

    def _transport(
        self, envs: EnvState, i: int, state: TaskState, spec: TaskSpec, lay: dict[str, float]
    ) -> Waypoint:
        """Carry to above the goal (lift: to the goal) at the carry height."""
        st = envs.style
        obj = state.object_pos[i]
        half_h = lay.get("object_height_m", spec.object.height_m) / 2
        seq = ph.sequence_key(spec)
        goal = state.goal_pos[i]
        if not envs.plan_ok[i]:
            # taken over with the object already in the hand: measure how it is held
            r_tcp = np.asarray(matrix_from_quat(state.tcp_quat[i]))
            envs.offset_local[i] = r_tcp.T @ (obj - state.tcp_pos[i])
        if seq == "side_held":
            quat = envs.target_quat[i].copy()
            obj_t = goal.copy()
        else:
            z_c = ph.carry_bottom_z(spec, lay, float(st.carry_dz[i])) + half_h
            if seq == "side_placed":
                if envs.plan_ok[i]:  # our grasp: the same grasp, facing the goal
                    quat = ph.grasp_quat(spec, goal[:2], st, i)
                else:  # someone else's grasp: keep it, turned about the vertical
                    turn = float(np.arctan2(goal[1], goal[0]) - np.arctan2(obj[1], obj[0]))
                    quat = ph.turned_about_vertical(state.tcp_quat[i], turn)
                obj_t = np.array([goal[0], goal[1], z_c])
            else:
                quat = ph.upright_correction(state.tcp_quat[i], state.object_quat[i])
                slot = state.layout["slot_m"][i]
                obj_t = np.array([slot[0], slot[1], z_c])
        closed = self.closed_width(state, spec, i)
        return ph.tcp_for_object(obj_t, quat, envs.offset_local[i]), quat, closed, False

    def _set_down(
        self,
        envs: EnvState,
        i: int,
        name: str,
        state: TaskState,
        spec: TaskSpec,
        lay: dict[str, float],
    ) -> Waypoint:
        """Lower (place: onto the support; insertion: to just above the rack) or insert
        (down into the slot), the object turned upright."""
        obj = state.object_pos[i]
        half_h = lay.get("object_height_m", spec.object.height_m) / 2
        quat = ph.upright_correction(state.tcp_quat[i], state.object_quat[i])
        if ph.sequence_key(spec) == "side_placed":
            obj_t = state.goal_pos[i] + np.array([0.0, 0.0, 0.003])
        else:
            slot = state.layout["slot_m"][i]
            if name == "lower":
                z_c = lay.get("goal_top_m", 0.0) + 0.012 + half_h
            else:
                z_c = slot[2] + 0.001 + half_h
            obj_t = np.array([slot[0], slot[1], z_c])
        # re-measure where the object sits in the hand: it may have shifted since the
        # lift, and the slot leaves 1.5 mm of clearance
        r_tcp = np.asarray(matrix_from_quat(state.tcp_quat[i]))
        off = envs.offset_local[i] = r_tcp.T @ (obj - state.tcp_pos[i])
        envs.insert_offset[i] = state.tcp_pos[i] - obj
        closed = self.closed_width(state, spec, i)
        return ph.tcp_for_object(obj_t, quat, off), quat, closed, True

    def _back_off(
        self, i: int, name: str, state: TaskState, spec: TaskSpec, lay: dict[str, float]
    ) -> Waypoint:
        """Retreat from the placed object, or clear (back off before a re-approach)."""
        up = np.array([0.0, 0.0, 1.0])
        quat = state.tcp_quat[i].copy()
        if spec.grasp.kind == "side":
            axis = ph.approach_axis(quat)
            pos = state.tcp_pos[i] - 0.10 * axis + 0.04 * up
        else:
            pos = state.tcp_pos[i] + 0.10 * up
        grip = GRIPPER_OPEN_M
        width = float(np.sum(state.finger_pos[i]))
        radius = lay.get("object_radius_m", spec.object.radius_m)
        if name == "clear" and width < 2.0 * radius - 0.002:
            # fingers closed beside the object, not around it: opening them here would
            # sweep a finger into it (taken over measured: a vial knocked over or flung
            # off its stand); back off as they are, the approach opens them far away
            grip = float(np.clip(width, 0.0, GRIPPER_OPEN_M))
        return pos, quat, grip, False

    # ------------------------------------------------------------------ grasp plan
    def plan_grasp(self, envs: EnvState, i: int, state: TaskState, spec: TaskSpec) -> None:
        """Choose env `i`'s grasp orientation and solve grasp <- pre-grasp <- approach.

        Side grasps have two hand orientations (flipped 180 degrees about the approach axis)
        and a pitch: the style's pitch is tried first, steeper ones when the arm would come
        within `MARGIN_RAD` of a joint limit (objects close to the base). Among the options
        the posture closest to the natural one facing the object wins, the style's hand
        orientation unless it is clearly worse (0.3 rad). The chain is solved backwards from
        the grasp so that the three waypoints share one arm posture.
        """
        obj = state.object_pos[i]
        st = envs.style
        nominal = self.approach_seeds(spec, obj, state.joint_pos[i])[0]
        side = spec.grasp.kind == "side"
        flips = [bool(st.flip[i]), not bool(st.flip[i])] if side else [bool(st.flip[i])]
        pitch0 = float(st.pitch[i])
        pitches = [pitch0 + np.radians(d) for d in PITCH_STEPS_DEG] if side else [pitch0]
        best: tuple[float, float, bool, np.ndarray, np.ndarray, np.ndarray, float] | None = None
        g = ph.grasp_point(spec, obj, st, i)
        top_z = float(obj[2] + spec.object.height_m / 2)
        for pitch in pitches:
            for k, flip in enumerate(flips):
                st.flip[i], st.pitch[i] = flip, pitch
                quat = ph.grasp_quat(spec, obj[:2], st, i)
                chain = self._solve_chain(st, i, g, quat, spec, top_z + CLEAR_ABOVE_M)
                if chain is None:
                    continue
                qs, positions, margin = chain
                score = float(np.linalg.norm(qs[2] - nominal)) + (0.3 if k else 0.0)
                score += 10.0 * max(0.0, MARGIN_RAD - margin)
                if best is None or score < best[0]:
                    best = (score, pitch, flip, quat, qs, positions, margin)
            if best is not None and best[6] >= MARGIN_RAD:
                break
        envs.plan_obj[i] = obj
        if best is None:  # unreachable: the approach waypoint's IK will report it
            st.flip[i], st.pitch[i] = flips[0], pitch0
            envs.grasp_quat[i] = ph.grasp_quat(spec, obj[:2], st, i)
            envs.plan_ok[i] = False
            envs.plan_pos[i] = g
            return
        _, st.pitch[i], st.flip[i], envs.grasp_quat[i], envs.plan_q[i], envs.plan_pos[i], _ = best
        envs.plan_ok[i] = True

    def margin(self, q: np.ndarray) -> float:
        """The smallest distance of joints `q` `(7,)` to a joint limit (rad)."""
        return float(np.min(np.minimum(q - self._lower, self._upper - q)))

    def _solve_chain(
        self,
        st: ph.Style,
        i: int,
        g: np.ndarray,
        quat: np.ndarray,
        spec: TaskSpec,
        min_app_z: float,
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """IK of grasp, pre-grasp and approach (each seeded by the one after it); None if one
        fails. Returns joints `(3, 7)` and TCP positions `(3, 3)` in the order approach,
        pre-grasp, grasp, and the chain's smallest joint-limit margin (rad)."""
        up = np.array([0.0, 0.0, 1.0])
        best_g = None
        for seed in self.approach_seeds(spec, g):
            sol = self.ik().solve(g, quat, seed)
            if sol.success:
                best_g = sol
                break
        if best_g is None:
            return None
        if spec.grasp.kind == "side":
            pre = g - float(st.pre_dist[i]) * ph.approach_axis(quat)
        else:
            pre = g + float(st.pre_dist[i]) * up
        sol_pre = self.ik().solve(pre, quat, best_g.q, restart=False)
        if not sol_pre.success or np.max(np.abs(sol_pre.q - best_g.q)) > JUMP_RAD:
            return None  # the short approach would swing through another arm posture
        app = pre + float(st.pre_height[i]) * up if spec.grasp.kind == "side" else pre
        app[2] = max(app[2], min_app_z)
        sol_app = self.ik().solve(app, quat, sol_pre.q, restart=False)
        if not sol_app.success or np.max(np.abs(sol_app.q - sol_pre.q)) > JUMP_RAD:
            return None
        margin = min(self.margin(best_g.q), self.margin(sol_pre.q), self.margin(sol_app.q))
        return np.stack([sol_app.q, sol_pre.q, best_g.q]), np.stack([app, pre, g]), margin
