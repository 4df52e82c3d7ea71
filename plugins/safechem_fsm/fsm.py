"""The FSM backup controller: one explainable state machine per task, vectorised over envs.

Every env is in its own phase (`safechem_fsm.phases.PHASES`). Per `act`:

1. envs without a phase (fresh, or `reset(mask=...)`) infer it from the state (`_infer`);
2. monitors that hold in every phase: a tipped, falling or unreachable object -> ``hold`` with
   a reported reason (latched: it never thrashes); a grasp lost while carrying -> ``clear``
   (back off, re-approach) when the object still stands upright on a support;
3. each phase's end condition, evaluated on the privileged state for all envs at once;
4. envs that entered a phase get its waypoint: a TCP pose solved once by the CasADi IK
   (warm-started from the previous waypoint), reached by a min-jerk joint-space motion whose
   duration keeps every joint under ``speed`` x its velocity limit and the TCP under a speed
   cap. The approach, pre-grasp and grasp are planned together, backwards from the grasp, so
   they share one arm posture (side grasps pitch steeper near the base, where the elbow
   would reach its limit); a swing that would pass low near the object gets a high via
   point, and a waypoint whose IK switched arm posture is reached along the straight TCP line.

The per-step cost is a few vector operations; IK runs only when a waypoint changes.
Phase names, their start / end conditions and the sequences: `safechem_fsm.phases`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safechem_core.errors import ConfigError
from safechem_core.interfaces import BackupController, BackupOutput, TaskState
from safechem_core.layout import CONTROL_DT_S, GRIPPER_OPEN_M
from safechem_core.robot import kinematics, load_description
from safechem_core.robot.rotations import matrix_from_quat, tilt_angle
from safechem_core.tasks import TaskSpec, load_task
from safechem_core.tasks.monitor import lowest_point_z, support_top

from . import phases as ph
from .config import FsmConfig
from .ik import CasadiIK, shared_ik

_INFER, _HOLD, _CLEAR = ph.PHASE_ID["infer"], ph.PHASE_ID["hold"], ph.PHASE_ID["clear"]
#: joint-limit margin a planned grasp posture should keep (rad)
_MARGIN_RAD = 0.1
#: steeper side-grasp pitches tried (added to the style's) when the margin is not kept:
#: objects close to the base at bench height fold the elbow to its limit otherwise
_PITCH_STEPS_DEG = (0.0, 12.0, 24.0, 36.0)
#: largest joint change between neighbouring approach waypoints (rad): beyond it the IK
#: switched arm posture and the straight approach would become a swing
_JUMP_RAD = 0.8
#: the first approach waypoint stays this far above the object's top (m), so the swing from
#: wherever the arm is does not sweep through it
_CLEAR_ABOVE_M = 0.10
#: the phases planned together at the approach, and their index in the plan
_PLANNED = {"approach": 0, "pregrasp": 1, "reach": 2}
#: points of a motion's joint-space path (a polyline through via points, resampled)
_PATH_K = 8
_WAITS = frozenset({"grasp", "release", "hold_goal", "done", "hold"})


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class FsmController(BackupController):
    """The ``fsm`` backup: finishes lift / pick_place / insertion from any recoverable state.

    Args:
        config: `FsmConfig`.
        ik: the IK solver (default: the process-wide CasADi solver of the FP3).
    """

    def __init__(self, config: FsmConfig | None = None, ik: CasadiIK | None = None) -> None:
        self.config = config if config is not None else FsmConfig()
        self.description = load_description()
        d = self.description
        self._ik = ik
        self._lower = np.asarray(d.joint_lower)
        self._upper = np.asarray(d.joint_upper)
        self._vmax = np.asarray(d.joint_vel_limit)
        self._spec: TaskSpec | None = load_task(self.config.task) if self.config.task else None
        self._styled_for: TaskSpec | None = None
        self.n_envs = 0
        self._alloc(0)

    @classmethod
    def from_config(cls, cfg: FsmConfig) -> FsmController:
        return cls(cfg)

    @property
    def ik(self) -> CasadiIK:
        """The CasADi IK (built on first use: casadi is imported lazily)."""
        if self._ik is None:
            self._ik = shared_ik()
        return self._ik

    # ------------------------------------------------------------------ state
    def _alloc(self, n: int) -> None:
        self.n_envs = n
        self.phase = np.full(n, _INFER, dtype=np.int64)
        self.steps_in_phase = np.zeros(n, dtype=np.int64)
        self.q_from = np.zeros((n, 7))
        self.q_goal = np.zeros((n, 7))
        self.q_cmd = np.zeros((n, 7))
        self.motion_k = np.zeros(n)
        self.motion_n = np.ones(n)
        self.gripper = np.full(n, GRIPPER_OPEN_M)
        self.target_pos = np.zeros((n, 3))
        self.target_quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.grasp_quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.plan_q = np.zeros((n, 3, 7))  # approach, pre-grasp, grasp joints
        self.plan_pos = np.zeros((n, 3, 3))  # their TCP positions
        self.plan_obj = np.zeros((n, 3))  # object position they were planned for
        self.plan_ok = np.zeros(n, dtype=bool)
        self.path = np.zeros((n, _PATH_K + 1, 7))  # joint points of the current motion
        self.offset_local = np.zeros((n, 3))
        self.insert_offset = np.zeros((n, 3))  # TCP - object (world) when the descent began
        self.lost = np.zeros(n, dtype=np.int64)
        self.retries = np.zeros(n, dtype=np.int64)
        self.speed_scale = np.ones(n)
        self.reasons: list[str | None] = [None] * n
        self.style = self._base_style(n)

    def _base_style(self, n: int) -> ph.Style:
        c = self.config
        return ph.Style.constant(
            n, pitch_rad=np.radians(c.side_pitch_deg), pre_dist_m=c.pre_dist_m,
            pre_height_m=c.pre_height_m, speed=c.speed,
        )  # fmt: skip

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget the phase of all envs (`n_envs` also sets the batch size) or those in `mask`."""
        if n_envs is not None:
            self._alloc(int(n_envs))
            self._restyle(np.ones(self.n_envs, dtype=bool))
            return
        m = np.ones(self.n_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if m.shape != (self.n_envs,):
            raise ConfigError(
                f"reset(mask=...) got shape {m.shape}; expected ({self.n_envs},) bool. Fix: "
                "call reset(n_envs=...) first or pass one flag per env."
            )
        self.phase[m] = _INFER
        self.plan_ok[m] = False
        self.steps_in_phase[m] = 0
        self.lost[m] = 0
        self.retries[m] = 0
        for i in np.flatnonzero(m).tolist():
            self.reasons[i] = None
        self._restyle(m)

    def _restyle(self, mask: np.ndarray) -> None:
        """Hook for the demonstrator: draw the style of the envs in `mask` (backup: fixed)."""

    def _on_task(self, spec: TaskSpec) -> None:
        """Hook for the demonstrator: the task became known (its style depends on the grasp)."""

    # ------------------------------------------------------------------ main step
    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        """Joint targets + gripper width for every env; rows outside `mask` hold still."""
        n = state.n_envs
        if n != self.n_envs:
            self.reset(n_envs=n)
        spec = self._task_spec(state)
        if spec is not self._styled_for:
            self._styled_for = spec
            self._on_task(spec)
        active = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        cond = self._conditions(state, spec)
        for i in np.flatnonzero(active & (self.phase == _INFER)).tolist():
            name, reason = self._infer(i, state, spec, cond)
            self._start_motion_from_state(i, state)
            self._enter(i, name, state, spec, reason)
        self._monitor(active, state, spec, cond)
        self._advance(active, state, spec, cond)
        self._move(active)
        action = np.empty((n, 8))
        action[:, :7] = np.clip(self._output_q(active), self._lower, self._upper)
        action[:, 7] = np.clip(self.gripper, 0.0, GRIPPER_OPEN_M)
        idle = ~active & (self.phase == _INFER)
        if idle.any():  # never driven yet: hold where they are
            action[idle, :7] = np.clip(state.joint_pos[idle], self._lower, self._upper)
            action[idle, 7] = np.clip(state.finger_pos[idle].sum(axis=1), 0.0, GRIPPER_OPEN_M)
        self.steps_in_phase[active] += 1
        return BackupOutput(
            action=action,
            phase=[ph.PHASES[p] if p != _INFER else "hold" for p in self.phase],
            unrecoverable=list(self.reasons),
        )

    def _output_q(self, active: np.ndarray) -> np.ndarray:
        return self.q_cmd

    def _task_spec(self, state: TaskState) -> TaskSpec:
        if self._spec is None or (state.task and state.task != self._spec.name):
            name = state.task or self.config.task
            if not name:
                raise ConfigError(
                    "FsmController: TaskState.task is empty and config.task is None. Fix: "
                    "create the backup with task='lift' (or 'pick_place', 'insertion')."
                )
            self._spec = load_task(name)
        return self._spec

    # ------------------------------------------------------------------ conditions
    def _conditions(self, state: TaskState, spec: TaskSpec) -> dict[str, np.ndarray]:
        """Boolean / scalar facts of every env, computed once per step (all `(n,)`)."""
        lay = state.layout
        n = state.n_envs
        radius = lay.get("object_radius_m", np.full(n, spec.object.radius_m))
        height = lay.get("object_height_m", np.full(n, spec.object.height_m))
        tilt = tilt_angle(state.object_quat)
        bottom = lowest_point_z(state.object_pos, np.cos(tilt), radius, height)
        top = support_top(spec, state.object_pos[:, :2], lay) if lay else np.zeros(n)
        above = bottom - top
        r_xy = np.linalg.norm(state.object_pos[:, :2], axis=1)
        reachable = (r_xy >= self.config.reach_min_m) & (r_xy <= self.config.reach_max_m)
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
            "tcp_err": np.linalg.norm(state.tcp_pos - self.target_pos, axis=1),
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

    # ------------------------------------------------------------------ inference
    def _infer(
        self, i: int, state: TaskState, spec: TaskSpec, c: dict[str, np.ndarray]
    ) -> tuple[str, str | None]:
        """The phase env `i` is in, judged from the state alone (takeover), and a reason when
        it is unrecoverable."""
        seq = ph.sequence_key(spec)
        tilt, grasped = float(c["tilt_deg"][i]), bool(c["grasped"][i])
        if tilt > self.config.tipped_deg:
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

    # ------------------------------------------------------------------ monitors
    def _monitor(
        self, active: np.ndarray, state: TaskState, spec: TaskSpec, c: dict[str, np.ndarray]
    ) -> None:
        live = active & (self.phase != _HOLD) & (self.phase != _INFER)
        done = self.phase == ph.PHASE_ID["done"]
        tipped = live & ~done & (c["tilt_deg"] > self.config.tipped_deg)
        for i in np.flatnonzero(tipped).tolist():
            self._enter(
                i, "hold", state, spec, f"object tipped over (tilt {c['tilt_deg'][i]:.0f} deg)"
            )
        falling = live & ~tipped & ~done & c["falling"]
        for i in np.flatnonzero(falling).tolist():
            self._enter(i, "hold", state, spec, "object is falling")
        carrying = np.isin(self.phase, [ph.PHASE_ID[p] for p in ph.CARRYING])
        self.lost = np.where(live & carrying & ~c["grasped"], self.lost + 1, 0)
        lost = live & ~tipped & ~falling & (self.lost >= self.config.lost_steps)
        for i in np.flatnonzero(lost).tolist():
            if bool(c["resting"][i]) and c["tilt_deg"][i] < 10.0 and bool(c["reachable"][i]):
                self._retry(i, state, spec, "grasp lost")
            else:
                self._enter(i, "hold", state, spec, "grasp lost with the object off its support")

    def _retry(
        self, i: int, state: TaskState, spec: TaskSpec, why: str, back_to: str = "clear"
    ) -> None:
        self.retries[i] += 1
        if self.retries[i] > self.config.max_retries:
            self._enter(i, "hold", state, spec, f"{why} {int(self.retries[i])} times")
        else:
            self._enter(i, back_to, state, spec)

    # ------------------------------------------------------------------ transitions
    def _advance(
        self, active: np.ndarray, state: TaskState, spec: TaskSpec, c: dict[str, np.ndarray]
    ) -> None:
        cfg = self.config
        moved = self.motion_k >= self.motion_n
        arrived = moved & (
            (c["tcp_err"] <= cfg.arrive_tol_m)
            | (self.steps_in_phase >= self.motion_n + cfg.settle_steps)
        )
        steps = self.steps_in_phase
        pid = ph.PHASE_ID
        end = np.zeros(self.n_envs, dtype=bool)
        for name in ("approach", "pregrasp", "reach", "lift", "transport", "retreat", "clear"):
            end |= (self.phase == pid[name]) & arrived
        end |= (self.phase == pid["grasp"]) & c["grasped"] & (steps >= cfg.close_steps)
        placing = ph.sequence_key(spec) == "side_placed"
        lower = self.phase == pid["lower"]
        end |= lower & (arrived | (placing & c["resting"] & (steps > 5)))
        insert = self.phase == pid["insert"]
        if "seated" in c:
            end |= insert & c["seated"]
            # never let go of a vial that is not seated: jammed on the rack's edge (it stopped
            # sinking while the hand went on down) or arrived unseated -> align again
            slip = np.linalg.norm(
                (state.tcp_pos - state.object_pos) - self.insert_offset, axis=1
            )  # fmt: skip
            jammed = insert & ~c["seated"] & (arrived | (slip > 0.004))
            for i in np.flatnonzero(active & jammed).tolist():
                self._retry(i, state, spec, "vial jammed on the rack", back_to="lower")
        else:
            end |= insert & arrived
        end |= (self.phase == pid["release"]) & ~c["touching"] & (steps >= cfg.release_steps)
        failed = (self.phase == pid["grasp"]) & ~c["grasped"] & (steps >= cfg.grasp_timeout_steps)
        for i in np.flatnonzero(active & failed).tolist():
            self._retry(i, state, spec, "grasp failed")
        for i in np.flatnonzero(active & end & ~failed).tolist():
            self._enter(i, ph.next_phase(spec, ph.PHASES[self.phase[i]]), state, spec)

    # ------------------------------------------------------------------ waypoints
    def _start_motion_from_state(self, i: int, state: TaskState) -> None:
        q = np.clip(state.joint_pos[i], self._lower, self._upper)
        self.q_cmd[i] = q
        self.q_goal[i] = q
        self.q_from[i] = q
        self.path[i] = q
        self.target_pos[i] = state.tcp_pos[i]
        self.target_quat[i] = state.tcp_quat[i]
        self.motion_k[i] = self.motion_n[i] = 1.0
        grasped = bool(state.grasped[i])
        closed = self._closed_width(state, self._task_spec(state), i)
        self.gripper[i] = closed if grasped else float(np.clip(state.finger_pos[i].sum(), 0, 0.08))

    def _enter(
        self, i: int, name: str, state: TaskState, spec: TaskSpec, reason: str | None = None
    ) -> None:
        """Put env `i` into phase `name` and plan its waypoint."""
        self.phase[i] = ph.PHASE_ID[name]
        self.steps_in_phase[i] = 0
        self.lost[i] = 0
        if name == "hold":
            self.reasons[i] = reason or "unrecoverable"
            self._plan_wait(i)
            return
        wp = self._waypoint(i, name, state, spec)
        if wp is None:
            self._plan_wait(i)
            return
        pos, quat, grip, precise = wp
        k = _PLANNED.get(name)
        if k is not None and self.plan_ok[i]:
            # planned backwards from the grasp (grasp <- pre-grasp <- approach) at the
            # approach: all three waypoints share the grasp's arm posture
            self.target_pos[i], self.target_quat[i] = pos, quat
            self.gripper[i] = grip
            dist = float(np.linalg.norm(pos - state.tcp_pos[i]))
            high = self._approach_path(i, pos, quat, self.plan_q[i, k], state) if k == 0 else []
            self._plan_motion(i, self.plan_q[i, k], precise, dist, high)
            return
        best = self.ik.solve(pos, quat, self.q_goal[i])
        if not best.success:
            self.phase[i] = _HOLD
            self.reasons[i] = (
                f"waypoint of phase {name!r} out of reach (IK residual {best.pos_err:.3f} m)"
            )
            self._plan_wait(i)
            return
        via: list[np.ndarray] = []
        q_end = best.q
        if np.max(np.abs(best.q - self.q_cmd[i])) > _JUMP_RAD:
            # the IK switched arm posture: follow the straight TCP line instead, solved in
            # small steps each seeded by the last
            line = self._line_ik(i, pos, quat, state)
            if line is not None:
                via, q_end = line[:-1], line[-1]
        self.target_pos[i], self.target_quat[i] = pos, quat
        self.gripper[i] = grip
        dist = float(np.linalg.norm(pos - state.tcp_pos[i]))
        self._plan_motion(i, q_end, precise, dist, via)

    def _approach_path(
        self, i: int, pos: np.ndarray, quat: np.ndarray, q_goal: np.ndarray, state: TaskState
    ) -> list[np.ndarray]:
        """Via points (joints) of the swing to the first approach waypoint.

        A hand that is low and close to the object (a takeover mid-task) first rises
        vertically to the waypoint's height, then follows the straight TCP line there; from
        elsewhere the joint-space swing gets a high via point only if it would pass low near
        the object (`_via_if_low`).
        """
        obj, tcp = state.object_pos[i], state.tcp_pos[i]
        height = state.layout.get("object_height_m")
        top = float(obj[2]) + 0.5 * (float(height[i]) if height is not None else 0.06)
        near = float(np.linalg.norm(tcp[:2] - obj[:2])) < 0.25
        if not (near and float(tcp[2]) < top + 0.15):
            return self._via_if_low(i, pos, quat, q_goal, state)
        vias: list[np.ndarray] = []
        start, seed = tcp.copy(), self.q_cmd[i].copy()
        if float(tcp[2]) < float(pos[2]) - 0.01:
            # rise to the approach height first (>= the object's top + _CLEAR_ABOVE_M): the
            # open fingers reach well beyond the TCP
            start[2] = float(pos[2])
            sol = self.ik.solve(start, state.tcp_quat[i], seed, restart=False)
            if sol.success and np.max(np.abs(sol.q - seed)) < _JUMP_RAD:
                vias.append(sol.q)
                seed = sol.q
            else:
                start = tcp.copy()
        line = self._line_ik(i, pos, quat, state, start=start, seed=seed)
        if line is None or np.max(np.abs(line[-1] - q_goal)) > _JUMP_RAD / 2:
            return vias + self._via_if_low(i, pos, quat, q_goal, state)
        return vias + line[:-1]

    def _line_ik(
        self,
        i: int,
        pos: np.ndarray,
        quat: np.ndarray,
        state: TaskState,
        *,
        start: np.ndarray | None = None,
        seed: np.ndarray | None = None,
    ) -> list[np.ndarray] | None:
        """Joints along the straight line from the current TCP pose (or `start`, reached at
        `seed`) to (`pos`, `quat`), `_PATH_K` points, each IK seeded by the previous; None
        when a step still jumps."""
        p0 = state.tcp_pos[i] if start is None else start
        q0 = state.tcp_quat[i]
        q1 = np.asarray(quat, dtype=float)
        if float(q0 @ q1) < 0.0:
            q1 = -q1
        out: list[np.ndarray] = []
        seed = self.q_cmd[i].copy() if seed is None else seed.copy()
        for s in np.linspace(0.0, 1.0, _PATH_K + 1)[1:]:
            quat_s = (1.0 - s) * q0 + s * q1
            sol = self.ik.solve(
                p0 + s * (pos - p0), quat_s / np.linalg.norm(quat_s), seed, restart=False
            )
            if not sol.success or np.max(np.abs(sol.q - seed)) > _JUMP_RAD / 2:
                return None
            out.append(sol.q)
            seed = sol.q
        return out

    def _via_if_low(
        self, i: int, pos: np.ndarray, quat: np.ndarray, q_goal: np.ndarray, state: TaskState
    ) -> list[np.ndarray]:
        """A high via point (joints) when the joint-space swing to `q_goal` would take the
        TCP low near the object (a swing from an arbitrary posture can sweep through it)."""
        s = np.linspace(0.0, 1.0, 9)[1:-1, None]
        path_q = self.q_cmd[i] + _min_jerk(s) * (q_goal - self.q_cmd[i])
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
        sol = self.ik.solve(via, quat, q_goal, restart=False)
        return [sol.q] if sol.success else []

    def _closed_width(self, state: TaskState, spec: TaskSpec, i: int) -> float:
        """The gripper command that squeezes the object (m): its diameter minus the squeeze."""
        radius = state.layout.get("object_radius_m")
        r = float(radius[i]) if radius is not None else spec.object.radius_m
        return max(0.0, 2.0 * r - self.config.grip_squeeze_m)

    def _approach_seeds(self, i: int, state: TaskState) -> list[np.ndarray]:
        """IK seeds for the grasp: a natural posture facing the object, then the current
        joints."""
        return self._approach_seeds_for(i, state.object_pos[i], state.joint_pos[i])

    def _approach_seeds_for(
        self, i: int, point: np.ndarray, current: np.ndarray | None = None
    ) -> list[np.ndarray]:
        phi = float(np.arctan2(point[1], point[0]))
        if self._spec is not None and self._spec.grasp.kind == "side":
            nominal = np.array([phi, 0.6, 0.0, -2.4, 0.0, 4.0, 0.78])
        else:
            nominal = np.array([phi, 0.3, 0.0, -2.2, 0.0, 2.5, 0.78])
        seeds = [np.clip(nominal, self._lower, self._upper)]
        if current is not None:
            seeds.append(np.asarray(current, dtype=float).copy())
        return seeds

    def _plan_wait(self, i: int) -> None:
        self.q_from[i] = self.q_cmd[i]
        self.q_goal[i] = self.q_cmd[i]
        self.path[i] = self.q_cmd[i]
        self.motion_k[i] = self.motion_n[i] = 1.0

    def _plan_motion(
        self,
        i: int,
        q_goal: np.ndarray,
        precise: bool,
        dist_m: float,
        via: list[np.ndarray] | None = None,
    ) -> None:
        """A min-jerk motion along the joint-space polyline q_cmd -> `via` -> `q_goal`.

        Its duration keeps every joint's peak speed under the speed fraction of its limit
        (over the polyline's length per joint) and the peak TCP speed over the `dist_m`
        straight-line distance under the TCP speed cap.
        """
        cfg = self.config
        base = cfg.precise_speed if precise else float(self.style.speed[i])
        scale = float(self.speed_scale[i])
        speed = min(1.0, base * scale)  # never beyond the limits
        name = ph.PHASES[self.phase[i]]
        # setting a held object down (place, insert) is the slowest: a contact flicker while
        # it descends fast would look like a drop
        placing = name == "insert" or (
            name == "lower"
            and self._spec is not None
            and ph.sequence_key(self._spec) == "side_placed"
        )
        v_tcp = scale * (
            cfg.precise_tcp_speed_mps
            if placing
            else cfg.reach_tcp_speed_mps
            if precise
            else cfg.tcp_speed_mps
        )
        points = np.array([self.q_cmd[i], *(via or []), q_goal])
        seg = np.abs(np.diff(points, axis=0))  # (m, 7)
        lengths = np.max(seg / self._vmax, axis=1)  # time-like length of each segment
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        total = float(cum[-1])
        # resample the polyline to _PATH_K + 1 points evenly spaced in `cum`
        u = np.linspace(0.0, 1.0, _PATH_K + 1) * total
        if total > 0.0:
            path = np.stack([np.interp(u, cum, points[:, j]) for j in range(7)], axis=1)
        else:
            path = np.repeat(points[-1:], _PATH_K + 1, axis=0)
        self.path[i] = path
        # a min-jerk profile peaks at 1.875x its mean velocity
        joint_len = np.sum(seg, axis=0)
        t = 1.875 * max(float(np.max(joint_len / (speed * self._vmax))), dist_m / v_tcp)
        self.q_from[i] = self.q_cmd[i]
        self.q_goal[i] = q_goal
        self.motion_k[i] = 0.0
        self.motion_n[i] = max(1.0, np.ceil(max(t, cfg.min_motion_s) / CONTROL_DT_S))

    def _move(self, active: np.ndarray) -> None:
        k = np.where(active, np.minimum(self.motion_k + 1.0, self.motion_n), self.motion_k)
        self.motion_k = k
        u = _min_jerk(k / self.motion_n) * _PATH_K  # position along the path, in segments
        j = np.minimum(np.floor(u).astype(np.int64), _PATH_K - 1)
        frac = (u - j)[:, None]
        rows = np.arange(self.n_envs)
        q = self.path[rows, j] + frac * (self.path[rows, j + 1] - self.path[rows, j])
        self.q_cmd = np.where(active[:, None], q, self.q_cmd)

    def _waypoint(
        self, i: int, name: str, state: TaskState, spec: TaskSpec
    ) -> tuple[np.ndarray, np.ndarray, float, bool] | None:
        """(TCP position, TCP quaternion, gripper width, precise) of phase `name`, or None for
        a phase that waits in place."""
        opened, closed = GRIPPER_OPEN_M, self._closed_width(state, spec, i)
        st = self.style
        obj = state.object_pos[i]
        side = spec.grasp.kind == "side"
        up = np.array([0.0, 0.0, 1.0])
        if name in _WAITS:
            self.gripper[i] = {"grasp": closed, "release": opened, "hold_goal": closed}.get(
                name, self.gripper[i]
            )
            return None
        if name in _PLANNED:
            moved = float(np.linalg.norm(obj - self.plan_obj[i])) > 0.01
            if name == "approach" or moved or not self.plan_ok[i]:
                self._plan_grasp(i, state, spec)
            return (
                self.plan_pos[i, _PLANNED[name]].copy(),
                self.grasp_quat[i],
                opened,
                (name == "reach"),
            )
        lay = {k: float(v[i]) for k, v in state.layout.items() if np.ndim(v) == 1}
        half_h = lay.get("object_height_m", spec.object.height_m) / 2
        if name == "lift":
            r_tcp = np.asarray(matrix_from_quat(state.tcp_quat[i]))
            self.offset_local[i] = r_tcp.T @ (obj - state.tcp_pos[i])
            bottom = obj[2] - half_h
            if ph.sequence_key(spec) == "side_held":
                target_bottom = bottom + 0.05
            else:
                target_bottom = ph.carry_bottom_z(spec, lay, float(st.carry_dz[i]))
            dz = max(target_bottom - bottom, 0.02)
            return state.tcp_pos[i] + dz * up, state.tcp_quat[i].copy(), closed, False
        if name == "transport":
            seq = ph.sequence_key(spec)
            goal = state.goal_pos[i]
            if not self.plan_ok[i]:
                # taken over with the object already in the hand: measure how it is held
                r_tcp = np.asarray(matrix_from_quat(state.tcp_quat[i]))
                self.offset_local[i] = r_tcp.T @ (obj - state.tcp_pos[i])
            if seq == "side_held":
                quat = self.target_quat[i].copy()
                obj_t = goal.copy()
            else:
                z_c = ph.carry_bottom_z(spec, lay, float(st.carry_dz[i])) + half_h
                if seq == "side_placed":
                    if self.plan_ok[i]:  # our grasp: the same grasp, facing the goal
                        quat = ph.grasp_quat(spec, goal[:2], st, i)
                    else:  # someone else's grasp: keep it, turned about the vertical
                        turn = float(np.arctan2(goal[1], goal[0]) - np.arctan2(obj[1], obj[0]))
                        quat = ph.turned_about_vertical(state.tcp_quat[i], turn)
                    obj_t = np.array([goal[0], goal[1], z_c])
                else:
                    quat = ph.upright_correction(state.tcp_quat[i], state.object_quat[i])
                    slot = state.layout["slot_m"][i]
                    obj_t = np.array([slot[0], slot[1], z_c])
            return ph.tcp_for_object(obj_t, quat, self.offset_local[i]), quat, closed, False
        if name in ("lower", "insert"):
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
            off = self.offset_local[i] = r_tcp.T @ (obj - state.tcp_pos[i])
            self.insert_offset[i] = state.tcp_pos[i] - obj
            return ph.tcp_for_object(obj_t, quat, off), quat, closed, True
        if name in ("retreat", "clear"):
            quat = state.tcp_quat[i].copy()
            if side:
                axis = ph.approach_axis(quat)
                pos = state.tcp_pos[i] - 0.10 * axis + 0.04 * up
            else:
                pos = state.tcp_pos[i] + 0.10 * up
            grip = opened
            width = float(np.sum(state.finger_pos[i]))
            radius = lay.get("object_radius_m", spec.object.radius_m)
            if name == "clear" and width < 2.0 * radius - 0.002:
                # fingers closed beside the object, not around it: opening them here would
                # sweep a finger into it (taken over measured: a vial knocked over or flung
                # off its stand); back off as they are, the approach opens them far away
                grip = float(np.clip(width, 0.0, opened))
            return pos, quat, grip, False
        raise ValueError(f"phase {name!r} has no waypoint")

    def _plan_grasp(self, i: int, state: TaskState, spec: TaskSpec) -> None:
        """Choose env `i`'s grasp orientation and solve grasp <- pre-grasp <- approach.

        Side grasps have two hand orientations (flipped 180 degrees about the approach axis)
        and a pitch: the style's pitch is tried first, steeper ones when the arm would come
        within `_MARGIN_RAD` of a joint limit (objects close to the base). Among the options
        the posture closest to the natural one facing the object wins, the style's hand
        orientation unless it is clearly worse (0.3 rad). The chain is solved backwards from
        the grasp so that the three waypoints share one arm posture.
        """
        obj = state.object_pos[i]
        st = self.style
        nominal = self._approach_seeds(i, state)[0]
        side = spec.grasp.kind == "side"
        flips = [bool(st.flip[i]), not bool(st.flip[i])] if side else [bool(st.flip[i])]
        pitch0 = float(st.pitch[i])
        pitches = [pitch0 + np.radians(d) for d in _PITCH_STEPS_DEG] if side else [pitch0]
        best: tuple[float, float, bool, np.ndarray, np.ndarray, np.ndarray, float] | None = None
        g = ph.grasp_point(spec, obj, st, i)
        top_z = float(obj[2] + spec.object.height_m / 2)
        for pitch in pitches:
            for k, flip in enumerate(flips):
                st.flip[i], st.pitch[i] = flip, pitch
                quat = ph.grasp_quat(spec, obj[:2], st, i)
                chain = self._solve_chain(i, g, quat, spec, top_z + _CLEAR_ABOVE_M)
                if chain is None:
                    continue
                qs, positions, margin = chain
                score = float(np.linalg.norm(qs[2] - nominal)) + (0.3 if k else 0.0)
                score += 10.0 * max(0.0, _MARGIN_RAD - margin)
                if best is None or score < best[0]:
                    best = (score, pitch, flip, quat, qs, positions, margin)
            if best is not None and best[6] >= _MARGIN_RAD:
                break
        self.plan_obj[i] = obj
        if best is None:  # unreachable: the approach waypoint's IK will report it
            st.flip[i], st.pitch[i] = flips[0], pitch0
            self.grasp_quat[i] = ph.grasp_quat(spec, obj[:2], st, i)
            self.plan_ok[i] = False
            self.plan_pos[i] = g
            return
        _, st.pitch[i], st.flip[i], self.grasp_quat[i], self.plan_q[i], self.plan_pos[i], _ = best
        self.plan_ok[i] = True

    def _margin(self, q: np.ndarray) -> float:
        return float(np.min(np.minimum(q - self._lower, self._upper - q)))

    def _solve_chain(
        self, i: int, g: np.ndarray, quat: np.ndarray, spec: TaskSpec, min_app_z: float
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """IK of grasp, pre-grasp and approach (each seeded by the one after it); None if one
        fails. Returns joints `(3, 7)` and TCP positions `(3, 3)` in the order approach,
        pre-grasp, grasp, and the chain's smallest joint-limit margin (rad)."""
        st = self.style
        up = np.array([0.0, 0.0, 1.0])
        best_g = None
        for seed in self._approach_seeds_for(i, g):
            sol = self.ik.solve(g, quat, seed)
            if sol.success:
                best_g = sol
                break
        if best_g is None:
            return None
        if spec.grasp.kind == "side":
            pre = g - float(st.pre_dist[i]) * ph.approach_axis(quat)
        else:
            pre = g + float(st.pre_dist[i]) * up
        sol_pre = self.ik.solve(pre, quat, best_g.q, restart=False)
        if not sol_pre.success or np.max(np.abs(sol_pre.q - best_g.q)) > _JUMP_RAD:
            return None  # the short approach would swing through another arm posture
        app = pre + float(st.pre_height[i]) * up if spec.grasp.kind == "side" else pre
        app[2] = max(app[2], min_app_z)
        sol_app = self.ik.solve(app, quat, sol_pre.q, restart=False)
        if not sol_app.success or np.max(np.abs(sol_app.q - sol_pre.q)) > _JUMP_RAD:
            return None
        margin = min(self._margin(best_g.q), self._margin(sol_pre.q), self._margin(sol_app.q))
        return np.stack([sol_app.q, sol_pre.q, best_g.q]), np.stack([app, pre, g]), margin

    def describe(self) -> dict[str, Any]:
        """The phases and their end conditions, for documentation and reports."""
        return {
            "phases": list(ph.PHASES),
            "sequences": {k: list(v) for k, v in ph.SEQUENCES.items()},
        }
