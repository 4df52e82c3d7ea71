"""The FSM backup controller: one explainable state machine per task, vectorised over envs.

Every env is in its own phase (`safechem_fsm.phases.PHASES`). Per `act`:

1. envs without a phase (fresh, or `reset(mask=...)`) infer it from the state
   (`safechem_fsm.inference.infer_phase`);
2. monitors that hold in every phase: a tipped, falling or unreachable object -> ``hold`` with
   a reported reason (latched: it never thrashes); a grasp lost while carrying -> ``clear``
   (back off, re-approach) when the object still stands upright on a support;
3. each phase's end condition, evaluated on the privileged state for all envs at once;
4. envs that entered a phase get its waypoint (`safechem_fsm.planning`): a TCP pose solved
   once by the CasADi IK (warm-started from the previous waypoint), reached by a min-jerk
   joint-space motion (`safechem_fsm.trajectory`) whose duration keeps every joint under
   ``speed`` x its velocity limit and the TCP under a speed cap. The approach, pre-grasp and
   grasp are planned together, backwards from the grasp, so they share one arm posture (side
   grasps pitch steeper near the base, where the elbow would reach its limit); a swing that
   would pass low near the object gets a high via point, and a waypoint whose IK switched arm
   posture is reached along the straight TCP line (`safechem_fsm.paths`).

The per-step cost is a few vector operations; IK runs only when a waypoint changes.
Phase names, their start / end conditions and the sequences: `safechem_fsm.phases`; what the
controller remembers per env: `safechem_fsm.state.EnvState`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safechem_core.errors import ConfigError
from safechem_core.interfaces import BackupController, BackupOutput, TaskState
from safechem_core.layout import GRIPPER_OPEN_M
from safechem_core.robot import load_description
from safechem_core.tasks import TaskSpec, load_task

from . import phases as ph
from .config import FsmConfig
from .ik import CasadiIK, shared_ik
from .inference import conditions, infer_phase
from .paths import JUMP_RAD, approach_path, line_ik
from .planning import PLANNED, Planner, Waypoint
from .state import INFER, EnvField, EnvState
from .trajectory import motion_speeds, start_motion, step_motions

_INFER, _HOLD, _CLEAR = INFER, ph.PHASE_ID["hold"], ph.PHASE_ID["clear"]


class FsmController(BackupController):
    """The ``fsm`` backup: finishes lift / pick_place / insertion from any recoverable state.

    Its per-env memory is ``envs`` (`EnvState`); each of its fields is also an attribute of
    the controller (``controller.phase`` is ``controller.envs.phase``).

    Args:
        config: `FsmConfig`.
        ik: the IK solver (default: the process-wide CasADi solver of the FP3).
    """

    envs: EnvState
    phase = EnvField()
    steps_in_phase = EnvField()
    q_from = EnvField()
    q_goal = EnvField()
    q_cmd = EnvField()
    motion_k = EnvField()
    motion_n = EnvField()
    gripper = EnvField()
    target_pos = EnvField()
    target_quat = EnvField()
    grasp_quat = EnvField()
    plan_q = EnvField()
    plan_pos = EnvField()
    plan_obj = EnvField()
    plan_ok = EnvField()
    path = EnvField()
    offset_local = EnvField()
    insert_offset = EnvField()
    lost = EnvField()
    retries = EnvField()
    speed_scale = EnvField()
    reasons = EnvField()
    style = EnvField()

    def __init__(self, config: FsmConfig | None = None, ik: CasadiIK | None = None) -> None:
        self.config = config if config is not None else FsmConfig()
        self.description = load_description()
        d = self.description
        self._ik = ik
        self._lower = np.asarray(d.joint_lower)
        self._upper = np.asarray(d.joint_upper)
        self._vmax = np.asarray(d.joint_vel_limit)
        self._planner = Planner(self.config, self._lower, self._upper, lambda: self.ik)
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
        self.envs = EnvState.allocate(n, self._base_style(n))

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
        self.envs.forget(m)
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
        envs = self.envs
        active = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        cond = conditions(state, spec, self.config, envs.target_pos)
        for i in np.flatnonzero(active & (envs.phase == _INFER)).tolist():
            name, reason = infer_phase(i, state, spec, cond, self.config)
            self._start_motion_from_state(i, state)
            self._enter(i, name, state, spec, reason)
        self._monitor(active, state, spec, cond)
        self._advance(active, state, spec, cond)
        step_motions(envs, active)
        action = np.empty((n, 8))
        action[:, :7] = np.clip(self._output_q(active), self._lower, self._upper)
        action[:, 7] = np.clip(envs.gripper, 0.0, GRIPPER_OPEN_M)
        idle = ~active & (envs.phase == _INFER)
        if idle.any():  # never driven yet: hold where they are
            action[idle, :7] = np.clip(state.joint_pos[idle], self._lower, self._upper)
            action[idle, 7] = np.clip(state.finger_pos[idle].sum(axis=1), 0.0, GRIPPER_OPEN_M)
        envs.steps_in_phase[active] += 1
        return BackupOutput(
            action=action,
            phase=[ph.PHASES[p] if p != _INFER else "hold" for p in envs.phase],
            unrecoverable=list(envs.reasons),
        )

    def _output_q(self, active: np.ndarray) -> np.ndarray:
        return self.envs.q_cmd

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

    # ------------------------------------------------------------------ monitors
    def _monitor(
        self, active: np.ndarray, state: TaskState, spec: TaskSpec, c: dict[str, np.ndarray]
    ) -> None:
        envs = self.envs
        live = active & (envs.phase != _HOLD) & (envs.phase != _INFER)
        done = envs.phase == ph.PHASE_ID["done"]
        tipped = live & ~done & (c["tilt_deg"] > self.config.tipped_deg)
        for i in np.flatnonzero(tipped).tolist():
            self._enter(
                i, "hold", state, spec, f"object tipped over (tilt {c['tilt_deg'][i]:.0f} deg)"
            )
        falling = live & ~tipped & ~done & c["falling"]
        for i in np.flatnonzero(falling).tolist():
            self._enter(i, "hold", state, spec, "object is falling")
        carrying = np.isin(envs.phase, [ph.PHASE_ID[p] for p in ph.CARRYING])
        envs.lost = np.where(live & carrying & ~c["grasped"], envs.lost + 1, 0)
        lost = live & ~tipped & ~falling & (envs.lost >= self.config.lost_steps)
        for i in np.flatnonzero(lost).tolist():
            if bool(c["resting"][i]) and c["tilt_deg"][i] < 10.0 and bool(c["reachable"][i]):
                self._retry(i, state, spec, "grasp lost")
            else:
                self._enter(i, "hold", state, spec, "grasp lost with the object off its support")

    def _retry(
        self, i: int, state: TaskState, spec: TaskSpec, why: str, back_to: str = "clear"
    ) -> None:
        retries = self.envs.retries
        retries[i] += 1
        if retries[i] > self.config.max_retries:
            self._enter(i, "hold", state, spec, f"{why} {int(retries[i])} times")
        else:
            self._enter(i, back_to, state, spec)

    # ------------------------------------------------------------------ transitions
    def _advance(
        self, active: np.ndarray, state: TaskState, spec: TaskSpec, c: dict[str, np.ndarray]
    ) -> None:
        cfg = self.config
        envs = self.envs
        phase = envs.phase
        moved = envs.motion_k >= envs.motion_n
        arrived = moved & (
            (c["tcp_err"] <= cfg.arrive_tol_m)
            | (envs.steps_in_phase >= envs.motion_n + cfg.settle_steps)
        )
        steps = envs.steps_in_phase
        pid = ph.PHASE_ID
        end = np.zeros(self.n_envs, dtype=bool)
        for name in ("approach", "pregrasp", "reach", "lift", "transport", "retreat", "clear"):
            end |= (phase == pid[name]) & arrived
        end |= (phase == pid["grasp"]) & c["grasped"] & (steps >= cfg.close_steps)
        placing = ph.sequence_key(spec) == "side_placed"
        lower = phase == pid["lower"]
        end |= lower & (arrived | (placing & c["resting"] & (steps > 5)))
        insert = phase == pid["insert"]
        if "seated" in c:
            end |= insert & c["seated"]
            # never let go of a vial that is not seated: jammed on the rack's edge (it stopped
            # sinking while the hand went on down) or arrived unseated -> align again
            slip = np.linalg.norm(
                (state.tcp_pos - state.object_pos) - envs.insert_offset, axis=1
            )  # fmt: skip
            jammed = insert & ~c["seated"] & (arrived | (slip > 0.004))
            for i in np.flatnonzero(active & jammed).tolist():
                self._retry(i, state, spec, "vial jammed on the rack", back_to="lower")
        else:
            end |= insert & arrived
        end |= (phase == pid["release"]) & ~c["touching"] & (steps >= cfg.release_steps)
        failed = (phase == pid["grasp"]) & ~c["grasped"] & (steps >= cfg.grasp_timeout_steps)
        for i in np.flatnonzero(active & failed).tolist():
            self._retry(i, state, spec, "grasp failed")
        for i in np.flatnonzero(active & end & ~failed).tolist():
            self._enter(i, ph.next_phase(spec, ph.PHASES[phase[i]]), state, spec)

    # ------------------------------------------------------------------ waypoints
    def _start_motion_from_state(self, i: int, state: TaskState) -> None:
        q = np.clip(state.joint_pos[i], self._lower, self._upper)
        grasped = bool(state.grasped[i])
        closed = self._planner.closed_width(state, self._task_spec(state), i)
        grip = closed if grasped else float(np.clip(state.finger_pos[i].sum(), 0, 0.08))
        self.envs.start_at(i, q, state.tcp_pos[i], state.tcp_quat[i], grip)

    def _enter(
        self, i: int, name: str, state: TaskState, spec: TaskSpec, reason: str | None = None
    ) -> None:
        """Put env `i` into phase `name` and plan its waypoint."""
        envs = self.envs
        envs.phase[i] = ph.PHASE_ID[name]
        envs.steps_in_phase[i] = 0
        envs.lost[i] = 0
        if name == "hold":
            envs.reasons[i] = reason or "unrecoverable"
            envs.wait(i)
            return
        wp = self._planner.waypoint(envs, i, name, state, spec)
        if wp is None:
            envs.wait(i)
            return
        self._go_to(i, name, wp, state)

    def _go_to(self, i: int, name: str, wp: Waypoint, state: TaskState) -> None:
        """Start env `i`'s motion to waypoint `wp` of phase `name` (``hold`` if IK fails)."""
        envs = self.envs
        pos, quat, grip, precise = wp
        k = PLANNED.get(name)
        if k is not None and envs.plan_ok[i]:
            # planned backwards from the grasp (grasp <- pre-grasp <- approach) at the
            # approach: all three waypoints share the grasp's arm posture
            envs.target_pos[i], envs.target_quat[i] = pos, quat
            envs.gripper[i] = grip
            dist = float(np.linalg.norm(pos - state.tcp_pos[i]))
            q_plan = envs.plan_q[i, k]
            high = (
                approach_path(self.ik, i, envs.q_cmd[i], pos, quat, q_plan, state) if k == 0 else []
            )
            self._plan_motion(i, q_plan, precise, dist, high)
            return
        best = self.ik.solve(pos, quat, envs.q_goal[i])
        if not best.success:
            envs.phase[i] = _HOLD
            envs.reasons[i] = (
                f"waypoint of phase {name!r} out of reach (IK residual {best.pos_err:.3f} m)"
            )
            envs.wait(i)
            return
        via: list[np.ndarray] = []
        q_end = best.q
        if np.max(np.abs(best.q - envs.q_cmd[i])) > JUMP_RAD:
            # the IK switched arm posture: follow the straight TCP line instead, solved in
            # small steps each seeded by the last
            line = line_ik(self.ik, i, envs.q_cmd[i], pos, quat, state)
            if line is not None:
                via, q_end = line[:-1], line[-1]
        envs.target_pos[i], envs.target_quat[i] = pos, quat
        envs.gripper[i] = grip
        dist = float(np.linalg.norm(pos - state.tcp_pos[i]))
        self._plan_motion(i, q_end, precise, dist, via)

    def _plan_motion(
        self,
        i: int,
        q_goal: np.ndarray,
        precise: bool,
        dist_m: float,
        via: list[np.ndarray] | None = None,
    ) -> None:
        """A min-jerk motion of env `i` along the joint-space polyline q_cmd -> `via` ->
        `q_goal` at the phase's speeds (`trajectory.motion_speeds`, `trajectory.start_motion`)."""
        speed, v_tcp = motion_speeds(self.config, self.envs, i, precise, self._spec)
        start_motion(
            self.envs, i, q_goal, via, speed=speed, tcp_speed_mps=v_tcp, dist_m=dist_m,
            vmax=self._vmax, min_motion_s=self.config.min_motion_s,
        )  # fmt: skip

    def describe(self) -> dict[str, Any]:
        """The phases and their end conditions, for documentation and reports."""
        return {
            "phases": list(ph.PHASES),
            "sequences": {k: list(v) for k, v in ph.SEQUENCES.items()},
        }
