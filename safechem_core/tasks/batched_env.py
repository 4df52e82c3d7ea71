"""`BatchedTaskEnv`: everything of a `TaskEnv` that does not depend on the physics engine.

A simulator plugin subclasses it and implements four small hooks:

* `_reset_env(i, episode)`: put env ``i`` at the home pose, gripper open, holding those
  targets, with the object and fixtures where `episode` says, at rest;
* `_control_step(targets)`: apply `(n_envs, 8)` targets (already validated and clipped to
  `action_low` / `action_high`) and advance every env by one control step (1 / 50 s);
* `_read_env(i, raw)`: copy env ``i``'s current state into row ``i`` of the `RawState`;
* optionally `_render_env(i)` and `_close()`.

Joint targets are rate-limited (`rate_limit`, on by default) the same way for every engine:
each target moves at most ``joint_vel_limit x 0.02 s`` per control step, as libfranka's rate
limiter does for joint-position commands, brakes (at `BRAKE_DECEL_RAD_S2`) towards the ends
of the command band, and stays within the servo's lag at full speed (``kv / kp x v_max``) of
the joint, so that no target sequence drives a joint past its limit or its velocity limit.
The scripted plans of `safechem_core.tasks.scripted` stay below 0.8 of the velocity limits,
so the limiter leaves them alone.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..errors import SimulationError
from ..interfaces import TaskEnv, TaskState
from ..layout import ACTION_DIM, GRIPPER_OPEN_M, OBS_DIM
from ..robot import RobotDescription, load_description
from .episode import Episode, EpisodeSampler, layout_arrays
from .monitor import StepVerdict, TaskMonitor
from .registry import load_task
from .spec import TaskSpec

__all__ = ["BRAKE_DECEL_RAD_S2", "BatchedTaskEnv", "RawState", "control_substeps"]

#: deceleration of the rate-limited targets towards the ends of the command band (rad/s²);
#: the arm's heaviest axis (joint 1, ~3 kg·m² stretched out) then needs ~15 N·m of its 87 N·m
BRAKE_DECEL_RAD_S2 = 5.0


@dataclass
class RawState:
    """What a simulator reports per env, in the robot base frame; row ``i`` is env ``i``.

    Quaternions are (w, x, y, z) in either sign (the base class canonicalises them).
    """

    joint_pos: np.ndarray  # (n, 7) rad
    joint_vel: np.ndarray  # (n, 7) rad/s
    finger_pos: np.ndarray  # (n, 2) m (left, right)
    tcp_pos: np.ndarray  # (n, 3) m
    tcp_quat: np.ndarray  # (n, 4)
    object_pos: np.ndarray  # (n, 3) m, the object's centre
    object_quat: np.ndarray  # (n, 4)
    object_linvel: np.ndarray  # (n, 3) m/s, base frame
    object_angvel: np.ndarray  # (n, 3) rad/s, base frame
    finger_contacts: np.ndarray  # (n, 2) bool: left, right pad touches the object
    wrist_force: np.ndarray  # (n, 3) N, flange frame (what the hand exerts on link 7)
    wrist_torque: np.ndarray  # (n, 3) N·m, flange frame

    @classmethod
    def zeros(cls, n_envs: int) -> RawState:
        """All-zero arrays for `n_envs` envs (unit quaternions)."""
        out = cls(**{f.name: np.zeros((n_envs, _WIDTHS[f.name])) for f in fields(cls)})
        out.finger_contacts = np.zeros((n_envs, 2), dtype=bool)
        out.tcp_quat[:, 0] = 1.0
        out.object_quat[:, 0] = 1.0
        return out

    def finite_rows(self) -> np.ndarray:
        """`(n,)` bool: every float of the env's state is finite."""
        # NaN and inf survive a sum: one reduction per field and one isfinite, not a
        # isfinite + all per field (this runs every control step)
        total = np.zeros(self.joint_pos.shape[0])
        for name in _FLOAT_FIELDS:
            total += getattr(self, name).sum(axis=1)
        return np.isfinite(total)


_WIDTHS = {
    "joint_pos": 7,
    "joint_vel": 7,
    "finger_pos": 2,
    "tcp_pos": 3,
    "tcp_quat": 4,
    "object_pos": 3,
    "object_quat": 4,
    "object_linvel": 3,
    "object_angvel": 3,
    "finger_contacts": 2,
    "wrist_force": 3,
    "wrist_torque": 3,
}
_FLOAT_FIELDS = tuple(name for name in _WIDTHS if name != "finger_contacts")


def _canonical(q: np.ndarray) -> np.ndarray:
    """`(n, 4)` quaternions with w >= 0 (a copy)."""
    return np.where(q[:, :1] < 0.0, -q, q)


class BatchedTaskEnv(TaskEnv):
    """`n_envs` environments of one task; the engine-independent part (see module doc).

    Args:
        task: task name or spec.
        n_envs: batch size.
        seed: seed of the first reset without a seed (None: OS entropy).
        max_episode_steps: truncation (None: the task's own).
        description: robot description (None: FP3).
        rate_limit: rate-limit the joint targets (see the module doc).

    Subclasses call ``super().__init__`` first (it sets `spec`, `description`, the action
    bounds and `home`), then build their engine state.
    """

    seeds_per_env = True  # reset(seed=array) gives each env the episode of its own seed

    def __init__(
        self,
        task: str | TaskSpec,
        n_envs: int = 1,
        seed: int | None = None,
        *,
        max_episode_steps: int | None = None,
        description: RobotDescription | None = None,
        rate_limit: bool = True,
    ) -> None:
        self.spec: TaskSpec = load_task(task) if isinstance(task, str) else task
        self.task = self.spec.name
        self.n_envs = int(n_envs)
        if self.n_envs < 1:
            raise ValueError(f"n_envs={n_envs}; use an int >= 1")
        self.max_episode_steps = int(max_episode_steps or self.spec.max_episode_steps)
        self.description = description if description is not None else load_description()
        d = self.description
        # targets are clipped to the description's command band (the joint limits minus a
        # guard band), so that servo overshoot never carries a joint past its limit
        self._low = np.r_[np.asarray(d.command_lower, dtype=float), 0.0]
        self._high = np.r_[np.asarray(d.command_upper, dtype=float), GRIPPER_OPEN_M]
        self.home = np.asarray(d.home, dtype=float)
        self._target = np.tile(self.home, (self.n_envs, 1))  # last applied joint targets
        self._rate_limit = bool(rate_limit)
        self._vmax = np.asarray(d.joint_vel_limit, dtype=float)
        # the servo lag at full speed (kv / kp x v_max; every engine matches the servo's lag
        # kv / kp): a target further from the joint would drive it past its velocity limit
        self._lead = self._vmax * np.asarray(d.kv, dtype=float) / np.asarray(d.kp, dtype=float)
        self._vmax_dt = self._vmax * self.control_dt_s
        self._brake = np.sqrt(2.0 * BRAKE_DECEL_RAD_S2) * self.control_dt_s
        self.sampler = EpisodeSampler(self.spec, self.n_envs, seed)
        self.monitor = TaskMonitor(self.spec, self.n_envs)
        self.episodes: list[Episode | None] = [None] * self.n_envs
        self.layout: dict[str, np.ndarray] = {}
        self.steps = np.zeros(self.n_envs, dtype=np.int64)
        self.raw = RawState.zeros(self.n_envs)
        self._verdict: StepVerdict | None = None
        self._reset_done = False

    # ------------------------------------------------------------------ engine hooks
    @abc.abstractmethod
    def _reset_env(self, i: int, episode: Episode) -> None:
        """Put env `i` at home (gripper open, holding both) with `episode`'s scene, at rest."""

    @abc.abstractmethod
    def _control_step(self, targets: np.ndarray) -> None:
        """Apply `(n_envs, 8)` targets (rad, m; clipped and rate-limited) and advance every
        env 1 / 50 s."""

    @abc.abstractmethod
    def _read_env(self, i: int, raw: RawState) -> None:
        """Copy env `i`'s current state into row `i` of `raw`."""

    def _render_env(self, i: int) -> np.ndarray:
        """An RGB frame `(H, W, 3)` uint8 of env `i`."""
        return super().render(i)

    def _close(self) -> None:
        """Free engine resources."""

    # ------------------------------------------------------------------ bounds
    @property
    def action_low(self) -> np.ndarray:
        return self._low.copy()

    @property
    def action_high(self) -> np.ndarray:
        return self._high.copy()

    # ------------------------------------------------------------------ reset
    def reset(
        self, seed: int | np.ndarray | None = None, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw new episodes (all envs, or those in `mask`) and reset them to the home pose."""
        if seed is not None and not isinstance(seed, int | np.integer) and np.ndim(seed) != 1:
            raise ValueError(
                f"seed={seed!r}: pass an int (the batch's seed) or an int array (n_envs,) "
                "with one episode seed per env"
            )
        drawn = self.sampler.draw(
            seed=None if seed is None else seed if np.ndim(seed) == 1 else int(seed), mask=mask
        )
        return self._apply_episodes(drawn)

    def reset_to(
        self, episodes: Sequence[Episode], mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset envs to given `Episode` records (e.g. drawn by another simulator).

        Args:
            episodes: one per env in `mask` (all envs when None), in env order.
        """
        idx = list(range(self.n_envs)) if mask is None else np.flatnonzero(mask).tolist()
        if len(episodes) != len(idx):
            raise ValueError(
                f"reset_to got {len(episodes)} episodes for {len(idx)} envs; pass one Episode "
                "per env selected by mask"
            )
        for ep in episodes:
            if ep.task != self.task:
                raise ValueError(f"episode of task {ep.task!r} given to a {self.task!r} env")
        return self._apply_episodes(dict(zip(idx, episodes)))

    def _apply_episodes(self, drawn: dict[int, Episode]) -> tuple[np.ndarray, dict[str, Any]]:
        if not self._reset_done and len(drawn) != self.n_envs:
            raise SimulationError(
                "the first reset must reset every env; call reset() without a mask first"
            )
        for i, ep in drawn.items():
            self._reset_env(i, ep)
            self.episodes[i] = ep
            self.steps[i] = 0
            self._target[i] = self.home
            self._read_env(i, self.raw)
        self._reset_done = True
        self.layout = layout_arrays(self.spec, [e for e in self.episodes if e is not None])
        mask = np.zeros(self.n_envs, dtype=bool)
        mask[list(drawn)] = True
        self.monitor.reset(mask)
        verdict = self._evaluate(advance=False)
        info = {
            "success": np.zeros(self.n_envs, dtype=bool),
            "safety_violation": verdict.violation & mask,
            "violation_kind": [k if mask[i] else None for i, k in enumerate(verdict.kind)],
            "episodes": list(self.episodes),
        }
        return self._obs(), info

    # ------------------------------------------------------------------ step
    def _validate(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.n_envs, ACTION_DIM):
            raise ValueError(
                f"action has shape {a.shape}; expected ({self.n_envs}, {ACTION_DIM}): per env 7 "
                "joint targets (rad) + the gripper opening width (m). Fix: stack one row per env"
            )
        if not np.all(np.isfinite(a)):
            rows = np.flatnonzero(~np.all(np.isfinite(a), axis=1)).tolist()
            raise ValueError(
                f"action rows {rows} contain NaN or inf; they never reach the physics. Fix: "
                "check the policy's output (e.g. hold the current joints instead)"
            )
        return np.clip(a, self._low, self._high)

    def _limit_rate(self, wanted: np.ndarray) -> np.ndarray:
        """`(n, 7)` the next applied targets: at most the velocity limit per control period,
        slowing down (at `BRAKE_DECEL_RAD_S2`) towards the ends of the command band, and never
        further from the current joint position than the servo's lag at full speed, so that
        no joint outruns its velocity limit or reaches its limit faster than it can stop."""
        applied = self._target
        room_down = np.maximum(applied - self._low[:7], 0.0)  # >= 0 but for round-off
        room_up = np.maximum(self._high[:7] - applied, 0.0)
        # braking: at most sqrt(2 a room) per second; within 2 a dt^2 of the band's end this
        # already covers the whole remaining room, so the target reaches the end exactly.
        # (np.minimum/maximum rather than np.clip: this runs every control step)
        down = np.minimum(self._vmax_dt, self._brake * np.sqrt(room_down))
        up = np.minimum(self._vmax_dt, self._brake * np.sqrt(room_up))
        target = applied + np.minimum(np.maximum(wanted - applied, -down), up)
        q = self.raw.joint_pos  # where the joints are now (a blocked arm holds its target back)
        return np.minimum(np.maximum(target, q - self._lead), q + self._lead)

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One 50 Hz control step of every env; see `TaskEnv.step`."""
        if not self._reset_done:
            raise SimulationError("step() before reset(); call env.reset(seed=...) first")
        targets = self._validate(action)
        if self._rate_limit:
            targets[:, :7] = self._limit_rate(targets[:, :7])
        self._target = targets[:, :7].copy()
        self._control_step(targets)
        for i in range(self.n_envs):
            self._read_env(i, self.raw)
        ok = self.raw.finite_rows()
        if not np.all(ok):
            raise SimulationError(
                f"the physics of envs {np.flatnonzero(~ok).tolist()} diverged (non-finite "
                "state); reset those envs"
            )
        self.steps += 1
        verdict = self._evaluate(advance=True)
        success = verdict.success.copy()
        violation = verdict.violation.copy()
        terminated = success | violation
        truncated = (self.steps >= self.max_episode_steps) & ~terminated
        contacts = self.raw.finger_contacts
        info = {
            "success": success,
            "safety_violation": violation,
            "violation_kind": list(verdict.kind),
            "grasped": contacts[:, 0] & contacts[:, 1],
            "steps": self.steps.copy(),
        }
        return self._obs(), success.astype(np.float64), terminated, truncated, info

    # ------------------------------------------------------------------ tests and records
    def _evaluate(self, *, advance: bool) -> StepVerdict:
        r = self.raw
        self._verdict = self.monitor.update(
            r.object_pos,
            _canonical(r.object_quat),
            r.object_linvel,
            r.finger_contacts,
            self.layout["goal_m"],
            self.layout,
            advance=advance,
        )
        return self._verdict

    def _obs(self) -> np.ndarray:
        r = self.raw
        obs = np.empty((self.n_envs, OBS_DIM))
        obs[:, 0:3] = r.tcp_pos
        obs[:, 3:7] = _canonical(r.tcp_quat)
        obs[:, 7:9] = r.finger_pos
        obs[:, 9:16] = r.joint_pos
        obs[:, 16:23] = r.joint_vel
        obs[:, 23:26] = r.object_pos
        obs[:, 26:29] = self.layout["goal_m"]
        return obs

    def task_state(self) -> TaskState:
        """The privileged state after the last reset / step (see `TaskState`)."""
        if not self._reset_done or self._verdict is None:
            raise SimulationError("task_state() before reset(); call env.reset() first")
        r, v = self.raw, self._verdict
        extras = {k: np.asarray(x).copy() for k, x in v.extras.items()}
        extras["success"] = v.success.copy()
        return TaskState(
            joint_pos=r.joint_pos.copy(),
            joint_vel=r.joint_vel.copy(),
            finger_pos=r.finger_pos.copy(),
            tcp_pos=r.tcp_pos.copy(),
            tcp_quat=_canonical(r.tcp_quat),
            object_pos=r.object_pos.copy(),
            object_quat=_canonical(r.object_quat),
            object_linvel=r.object_linvel.copy(),
            object_angvel=r.object_angvel.copy(),
            goal_pos=self.layout["goal_m"].copy(),
            grasped=r.finger_contacts[:, 0] & r.finger_contacts[:, 1],
            finger_contacts=r.finger_contacts.copy(),
            wrist_force=r.wrist_force.copy(),
            wrist_torque=r.wrist_torque.copy(),
            step=self.steps.copy(),
            task=self.task,
            extras=extras,
            layout={k: x.copy() for k, x in self.layout.items()},
        )

    # ------------------------------------------------------------------ rendering, closing
    def render(self, env_index: int = 0) -> np.ndarray:
        """An RGB frame `(H, W, 3)` uint8 of env `env_index`."""
        if not 0 <= env_index < self.n_envs:
            raise ValueError(f"env_index={env_index} is outside 0..{self.n_envs - 1}")
        return self._render_env(env_index)

    def close(self) -> None:
        """Free the simulator's resources (idempotent)."""
        self._close()


def control_substeps(timestep_s: float) -> int:
    """Physics steps per 50 Hz control step; ValueError unless `timestep_s` divides 0.02 s."""
    from ..layout import CONTROL_DT_S

    ratio = CONTROL_DT_S / timestep_s
    if timestep_s <= 0 or abs(ratio - round(ratio)) > 1e-9:
        raise ValueError(
            f"timestep_s={timestep_s} does not divide the 0.02 s control period; choose e.g. "
            "0.002, 0.001 or 0.004"
        )
    return round(ratio)
