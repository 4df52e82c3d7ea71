"""`MujocoTaskEnv`: `n_envs` MuJoCo environments of one lab task (one MjModel, one MjData each).

Per control step (50 Hz) each env sets its controls and runs ``substeps`` physics steps,
split as ``mj_step2, mj_step x (substeps - 1), mj_step1`` (the same trajectory as
``substeps`` plain `mj_step` calls), so that the positions, velocities, sensors and contacts
read afterwards all describe the current state; only the wrist force / torque
(acceleration-stage sensors) are from the last substep. Everything that is not physics
(action checks, episode draws and bookkeeping, success / safety tests, observation,
`TaskState`, info) is the core's `safechem_core.tasks.batched_env.BatchedTaskEnv`.

Joint targets are clipped and rate-limited by the base class (the same for every engine);
`MujocoConfig.rate_limit` turns the rate limiter off.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safechem_core.errors import SimulationError, require
from safechem_core.layout import GRIPPER_OPEN_M
from safechem_core.robot import RobotDescription
from safechem_core.settings import settings_model
from safechem_core.tasks import Episode
from safechem_core.tasks.batched_env import BatchedTaskEnv, RawState, control_substeps

from .config import MujocoConfig
from .scene import STATE_SENSORS, SceneHandles, build_scene

mujoco = require("mujoco", "mujoco")

__all__ = ["MujocoTaskEnv"]


class MujocoTaskEnv(BatchedTaskEnv):
    """`n_envs` environments of one task in MuJoCo (see `TaskEnv` for the contract).

    Args:
        config: the settings (`MujocoConfig`: task, n_envs, seed, max_episode_steps,
            timestep_s, rate_limit, render_width / render_height, camera); None: validated from
            `fields`. The model is their one source of defaults and bounds.
        description: robot description (None: FP3); an object, not a setting.
        **fields: the settings by name, e.g. ``MujocoTaskEnv(task="lift", n_envs=2)``.
    """

    simulator = "mujoco"

    def __init__(
        self,
        config: MujocoConfig | None = None,
        *,
        description: RobotDescription | None = None,
        **fields: Any,
    ) -> None:
        self.config: MujocoConfig = settings_model(MujocoConfig, config, fields, "MujocoTaskEnv")
        cfg = self.config
        super().__init__(
            cfg.task,
            cfg.n_envs,
            cfg.seed,
            max_episode_steps=cfg.max_episode_steps,
            description=description,
            rate_limit=cfg.rate_limit,
        )
        timestep_s, camera = cfg.timestep_s, cfg.camera
        render_size = (cfg.render_width, cfg.render_height)
        self.substeps = control_substeps(timestep_s)
        mj_spec, self.handles = build_scene(self.spec, self.description, timestep_s=timestep_s)
        mj_spec.visual.global_.offwidth = max(640, render_size[0])
        mj_spec.visual.global_.offheight = max(480, render_size[1])
        self.model = mj_spec.compile()
        self.datas = [mujoco.MjData(self.model) for _ in range(self.n_envs)]
        if camera not in self.handles.cameras:
            raise SimulationError(
                f"camera {camera!r} is not in the scene; use one of {list(self.handles.cameras)}"
            )
        self._camera = camera
        self._render_size = render_size
        self._renderer: Any = None
        self._index_model(self.handles)

    def _index_model(self, h: SceneHandles) -> None:
        m = self.model
        r = h.robot
        self._qpos_arm = r.qpos_indices(m)
        self._qpos_fingers = r.finger_qpos_indices(m)
        self._act = r.actuator_indices(m)
        self._qpos_obj = int(m.joint(h.object_joint).qposadr[0])
        self._mocap_start = int(m.body(h.start_fixture).mocapid[0])
        self._mocap_goal = int(m.body(h.goal_fixture).mocapid[0]) if h.goal_fixture else -1
        sl: dict[str, slice] = {}
        for name, dim in (*STATE_SENSORS, (r.wrist_force, 3), (r.wrist_torque, 3)):
            adr = int(m.sensor(name).adr[0])
            sl[name] = slice(adr, adr + dim)
        # RawState field -> sensordata slice (the joint sensors are consecutive)
        self._fields = {
            "tcp_pos": sl["tcp_pos"],
            "tcp_quat": sl["tcp_quat"],
            "object_pos": sl["object_pos"],
            "object_quat": sl["object_quat"],
            "object_linvel": sl["object_linvel"],
            "object_angvel": sl["object_angvel"],
            "joint_pos": slice(sl["q1"].start, sl["q7"].stop),
            "joint_vel": slice(sl["dq1"].start, sl["dq7"].stop),
            "finger_pos": slice(sl["finger_left_pos"].start, sl["finger_right_pos"].stop),
            "wrist_force": sl[r.wrist_force],
            "wrist_torque": sl[r.wrist_torque],
        }
        for name, width in (("joint_pos", 7), ("joint_vel", 7), ("finger_pos", 2)):
            s = self._fields[name]
            if s.stop - s.start != width:
                raise SimulationError(f"scene sensors for {name} are not consecutive")
        c_left, c_right = sl["contact_left"].start, sl["contact_right"].start
        self._contact_cols = np.array([c_left, c_right])
        # every env's sensordata row lands in one buffer whose column slices ARE the float
        # fields of the base's `raw` state: reading an env is a single row copy
        self._sens = np.zeros((self.n_envs, m.nsensordata))
        for name, s in self._fields.items():
            setattr(self.raw, name, self._sens[:, s])

    # ------------------------------------------------------------------ engine hooks
    def _reset_env(self, i: int, episode: Episode) -> None:
        m, d = self.model, self.datas[i]
        mujoco.mj_resetData(m, d)
        d.qpos[self._qpos_arm] = self.home
        d.qpos[self._qpos_fingers] = GRIPPER_OPEN_M / 2
        d.qpos[self._qpos_obj : self._qpos_obj + 3] = episode.object_start_m
        d.qpos[self._qpos_obj + 3 : self._qpos_obj + 7] = (1.0, 0.0, 0.0, 0.0)
        d.mocap_pos[self._mocap_start] = episode.start_fixture_m
        if self._mocap_goal >= 0 and episode.goal_fixture_m is not None:
            d.mocap_pos[self._mocap_goal] = episode.goal_fixture_m
        d.ctrl[self._act] = np.r_[self.home, GRIPPER_OPEN_M]
        mujoco.mj_forward(m, d)

    def _control_step(self, targets: np.ndarray) -> None:
        m, n_inner, act = self.model, self.substeps - 1, self._act
        for i, d in enumerate(self.datas):
            d.ctrl[act] = targets[i]
            mujoco.mj_step2(m, d)
            if n_inner:
                mujoco.mj_step(m, d, nstep=n_inner)
            mujoco.mj_step1(m, d)

    def _read_env(self, i: int, raw: RawState) -> None:
        sens = self.datas[i].sensordata
        if raw is self.raw:
            self._sens[i] = sens  # fills row i of every float field (see _index_model)
        else:
            for name, sl in self._fields.items():
                getattr(raw, name)[i] = sens[sl]
        raw.finger_contacts[i] = sens[self._contact_cols] > 0.0

    def _render_env(self, i: int) -> np.ndarray:
        from .render import make_renderer, render_frame

        if self._renderer is None:
            self._renderer = make_renderer(self.model, *self._render_size)
        return render_frame(self._renderer, self.datas[i], self._camera)

    def _close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
