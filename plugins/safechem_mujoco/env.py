"""`MujocoTaskEnv`: `n_envs` MuJoCo environments of one lab task (one MjModel, one MjData each).

Per control step (50 Hz) each env sets its controls and runs ``substeps`` physics steps,
split as ``mj_step2, mj_step x (substeps - 1), mj_step1`` (the same trajectory as
``substeps`` plain `mj_step` calls), so that positions, velocities, sensors and contacts read
afterwards all describe the current state; only the wrist force / torque (acceleration-stage
sensors) are from the last substep. The task logic (randomisation, success, safety) comes from
`safechem_core.tasks`; this module only builds, steps and reads.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

# headless rendering: choose EGL before mujoco is first imported (OSMesa via MUJOCO_GL=osmesa)
if "mujoco" not in sys.modules and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from safechem_core.errors import SimulationError, require
from safechem_core.interfaces import TaskEnv, TaskState
from safechem_core.layout import ACTION_DIM, GRIPPER_OPEN_M, OBS_DIM
from safechem_core.robot import RobotDescription, load_description
from safechem_core.tasks import (
    Episode,
    EpisodeSampler,
    TaskMonitor,
    TaskSpec,
    layout_arrays,
    load_task,
)

from .config import MujocoConfig
from .scene import STATE_SENSORS, SceneHandles, build_scene

mujoco = require("mujoco", "mujoco")


def _sensor_slices(model: Any) -> dict[str, slice]:
    out = {}
    for name, dim in STATE_SENSORS:
        adr = int(model.sensor(name).adr[0])
        out[name] = slice(adr, adr + dim)
    return out


class MujocoTaskEnv(TaskEnv):
    """`n_envs` environments of one task in MuJoCo (see `TaskEnv` for the contract).

    Args:
        task: task name or spec.
        n_envs: batch size.
        seed: seed of the first reset without a seed (None: OS entropy).
        max_episode_steps: truncation (None: the task's own).
        timestep_s: physics step (s); must divide 0.02 s.
        description: robot description (None: FP3).
        render_size: (width, height) of `render` frames (px).
        camera: camera name of `render`.
    """

    simulator = "mujoco"

    def __init__(
        self,
        task: str | TaskSpec,
        n_envs: int = 1,
        seed: int | None = None,
        *,
        max_episode_steps: int | None = None,
        timestep_s: float = 0.002,
        description: RobotDescription | None = None,
        render_size: tuple[int, int] = (480, 360),
        camera: str = "overview",
    ) -> None:
        self.spec: TaskSpec = load_task(task) if isinstance(task, str) else task
        self.task = self.spec.name
        self.n_envs = int(n_envs)
        self.max_episode_steps = int(max_episode_steps or self.spec.max_episode_steps)
        self.description = description if description is not None else load_description()
        cfg = MujocoConfig(task=self.task, n_envs=self.n_envs, timestep_s=timestep_s)
        self.substeps = cfg.substeps
        mj_spec, self.handles = build_scene(self.spec, self.description, timestep_s=timestep_s)
        self.model = mj_spec.compile()
        self.datas = [mujoco.MjData(self.model) for _ in range(self.n_envs)]
        self._render_size = render_size
        if camera not in self.handles.cameras:
            raise SimulationError(
                f"camera {camera!r} is not in the scene; use one of {list(self.handles.cameras)}"
            )
        self._camera = camera
        self._renderer: Any = None
        self._index_model(self.handles)
        self.sampler = EpisodeSampler(self.spec, self.n_envs, seed)
        self.monitor = TaskMonitor(self.spec, self.n_envs)
        self.episodes: list[Episode | None] = [None] * self.n_envs
        self.layout: dict[str, np.ndarray] = {}
        self.steps = np.zeros(self.n_envs, dtype=np.int64)
        self._sens = np.zeros((self.n_envs, self.model.nsensordata))
        self._contacts = np.zeros((self.n_envs, 2), dtype=bool)
        self._ctrl = np.zeros((self.n_envs, self.model.nu))
        self._last: dict[str, Any] = {}
        self._reset_done = False

    @classmethod
    def from_config(cls, cfg: MujocoConfig) -> MujocoTaskEnv:
        """The plugin factory: build from a validated `MujocoConfig`."""
        return cls(
            cfg.task,
            cfg.n_envs,
            cfg.seed,
            max_episode_steps=cfg.max_episode_steps,
            timestep_s=cfg.timestep_s,
            render_size=(cfg.render_width, cfg.render_height),
            camera=cfg.camera,
        )

    # ------------------------------------------------------------------ model indices
    def _index_model(self, h: SceneHandles) -> None:
        m = self.model
        r = h.robot
        self._qpos_arm = r.qpos_indices(m)
        self._qvel_arm = r.qvel_indices(m)
        self._qpos_fingers = r.finger_qpos_indices(m)
        self._act = r.actuator_indices(m)
        obj_joint = m.joint(h.object_joint)
        self._qpos_obj = int(obj_joint.qposadr[0])
        self._qvel_obj = int(obj_joint.dofadr[0])
        self._geom_obj = int(m.geom(h.object_geom).id)
        self._geom_pads = np.array([m.geom(g).id for g in r.pad_geoms])
        self._mocap_start = int(m.body(h.start_fixture).mocapid[0])
        self._mocap_goal = int(m.body(h.goal_fixture).mocapid[0]) if h.goal_fixture else -1
        self._sl = _sensor_slices(m)
        f_adr = int(m.sensor(r.wrist_force).adr[0])
        t_adr = int(m.sensor(r.wrist_torque).adr[0])
        self._sl["wrist_force"] = slice(f_adr, f_adr + 3)
        self._sl["wrist_torque"] = slice(t_adr, t_adr + 3)
        lo = np.asarray(self.description.joint_lower, dtype=float)
        hi = np.asarray(self.description.joint_upper, dtype=float)
        self._low = np.r_[lo, 0.0]
        self._high = np.r_[hi, GRIPPER_OPEN_M]
        self._home = np.asarray(self.description.home, dtype=float)

    @property
    def action_low(self) -> np.ndarray:
        return self._low.copy()

    @property
    def action_high(self) -> np.ndarray:
        return self._high.copy()

    # ------------------------------------------------------------------ reset
    def reset(
        self, seed: int | None = None, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw new episodes (all envs, or those in `mask`) and reset them to the home pose."""
        drawn = self.sampler.draw(seed=seed, mask=mask)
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
        m = self.model
        full = self.n_envs if self._reset_done else len(drawn)
        if not self._reset_done and full != self.n_envs:
            raise SimulationError(
                "the first reset must reset every env; call reset() without a mask first"
            )
        for i, ep in drawn.items():
            d = self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[self._qpos_arm] = self._home
            d.qpos[self._qpos_fingers] = GRIPPER_OPEN_M / 2
            d.qpos[self._qpos_obj : self._qpos_obj + 3] = ep.object_start_m
            d.qpos[self._qpos_obj + 3 : self._qpos_obj + 7] = (1.0, 0.0, 0.0, 0.0)
            d.mocap_pos[self._mocap_start] = ep.start_fixture_m
            if self._mocap_goal >= 0 and ep.goal_fixture_m is not None:
                d.mocap_pos[self._mocap_goal] = ep.goal_fixture_m
            d.ctrl[self._act] = np.r_[self._home, GRIPPER_OPEN_M]
            mujoco.mj_forward(m, d)
            self.episodes[i] = ep
            self.steps[i] = 0
            self._read(i)
        self._reset_done = True
        self.layout = layout_arrays(self.spec, [e for e in self.episodes if e is not None])
        mask = np.zeros(self.n_envs, dtype=bool)
        mask[list(drawn)] = True
        self.monitor.reset(mask)
        self._evaluate(advance=False)
        info = {
            "success": np.zeros(self.n_envs, dtype=bool),
            "safety_violation": self._last["violation"] & mask,
            "violation_kind": [k if mask[i] else None for i, k in enumerate(self._last["kind"])],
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

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One 50 Hz control step of every env; see `TaskEnv.step`."""
        if not self._reset_done:
            raise SimulationError("step() before reset(); call env.reset(seed=...) first")
        a = self._validate(action)
        m, n_inner = self.model, self.substeps - 1
        act = self._act
        for i, d in enumerate(self.datas):
            d.ctrl[act] = a[i]
            mujoco.mj_step2(m, d)
            if n_inner:
                mujoco.mj_step(m, d, nstep=n_inner)
            mujoco.mj_step1(m, d)
            self._read(i)
        if not np.all(np.isfinite(self._sens)):
            bad = np.flatnonzero(~np.all(np.isfinite(self._sens), axis=1)).tolist()
            raise SimulationError(
                f"the physics of envs {bad} diverged (non-finite state); reset those envs"
            )
        self.steps += 1
        verdict = self._evaluate(advance=True)
        success = verdict.success.copy()
        violation = verdict.violation.copy()
        terminated = success | violation
        truncated = (self.steps >= self.max_episode_steps) & ~terminated
        info = {
            "success": success,
            "safety_violation": violation,
            "violation_kind": list(verdict.kind),
            "grasped": self._contacts[:, 0] & self._contacts[:, 1],
            "steps": self.steps.copy(),
        }
        return self._obs(), success.astype(np.float64), terminated, truncated, info

    # ------------------------------------------------------------------ reading
    def _read(self, i: int) -> None:
        d = self.datas[i]
        self._sens[i] = d.sensordata
        left = right = False
        if d.ncon:
            g = d.contact.geom
            touch = (g[:, 0] == self._geom_obj) | (g[:, 1] == self._geom_obj)
            if touch.any():
                other = g[touch].sum(axis=1) - self._geom_obj
                left = bool(np.any(other == self._geom_pads[0]))
                right = bool(np.any(other == self._geom_pads[1]))
        self._contacts[i] = (left, right)

    def _col(self, name: str) -> np.ndarray:
        return self._sens[:, self._sl[name]]

    def _canonical_quat(self, name: str) -> np.ndarray:
        q = self._col(name)
        return np.where(q[:, :1] < 0.0, -q, q)

    def _evaluate(self, *, advance: bool) -> Any:
        verdict = self.monitor.update(
            self._col("object_pos"),
            self._col("object_quat"),
            self._col("object_linvel"),
            self._contacts,
            self.layout["goal_m"],
            self.layout,
            advance=advance,
        )
        self._last = {
            "violation": verdict.violation,
            "kind": verdict.kind,
            "extras": verdict.extras,
            "success": verdict.success,
        }
        return verdict

    def _obs(self) -> np.ndarray:
        sl = self._sl
        obs = np.empty((self.n_envs, OBS_DIM))
        obs[:, 0:3] = self._sens[:, sl["tcp_pos"]]
        obs[:, 3:7] = self._canonical_quat("tcp_quat")
        obs[:, 7] = self._sens[:, sl["finger_left_pos"]][:, 0]
        obs[:, 8] = self._sens[:, sl["finger_right_pos"]][:, 0]
        obs[:, 9:16] = self._sens[:, sl["q1"].start : sl["q7"].stop]
        obs[:, 16:23] = self._sens[:, sl["dq1"].start : sl["dq7"].stop]
        obs[:, 23:26] = self._sens[:, sl["object_pos"]]
        obs[:, 26:29] = self.layout["goal_m"]
        return obs

    def task_state(self) -> TaskState:
        """The privileged state after the last reset / step (see `TaskState`)."""
        if not self._reset_done:
            raise SimulationError("task_state() before reset(); call env.reset() first")
        sl = self._sl
        extras = {k: np.asarray(v).copy() for k, v in self._last["extras"].items()}
        extras["success"] = self._last["success"].copy()
        return TaskState(
            joint_pos=self._sens[:, sl["q1"].start : sl["q7"].stop].copy(),
            joint_vel=self._sens[:, sl["dq1"].start : sl["dq7"].stop].copy(),
            finger_pos=np.stack(
                [
                    self._sens[:, sl["finger_left_pos"]][:, 0],
                    self._sens[:, sl["finger_right_pos"]][:, 0],
                ],
                axis=1,
            ),
            tcp_pos=self._col("tcp_pos").copy(),
            tcp_quat=self._canonical_quat("tcp_quat"),
            object_pos=self._col("object_pos").copy(),
            object_quat=self._canonical_quat("object_quat"),
            object_linvel=self._col("object_linvel").copy(),
            object_angvel=self._col("object_angvel").copy(),
            goal_pos=self.layout["goal_m"].copy(),
            grasped=self._contacts[:, 0] & self._contacts[:, 1],
            finger_contacts=self._contacts.copy(),
            wrist_force=self._col("wrist_force").copy(),
            wrist_torque=self._col("wrist_torque").copy(),
            step=self.steps.copy(),
            task=self.task,
            extras=extras,
            layout={k: v.copy() for k, v in self.layout.items()},
        )

    # ------------------------------------------------------------------ rendering
    def render(self, env_index: int = 0) -> np.ndarray:
        """An RGB frame `(H, W, 3)` uint8 of env `env_index` (see `safechem_mujoco.render`)."""
        from .render import make_renderer, render_frame

        if not 0 <= env_index < self.n_envs:
            raise ValueError(f"env_index={env_index} is outside 0..{self.n_envs - 1}")
        if self._renderer is None:
            self._renderer = make_renderer(self.model, *self._render_size)
        return render_frame(self._renderer, self.datas[env_index], self._camera)

    def close(self) -> None:
        """Free the renderer and the per-env data."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.datas = []


__all__ = ["MujocoTaskEnv"]
