"""`PybulletTaskEnv`: `n_envs` PyBullet environments of one lab task, one DIRECT client each.

Per control step (50 Hz) each env gets its joint / gripper targets (POSITION_CONTROL motors
with the description's matched gains and force limits, `safechem_pybullet.robot`) and runs
``substeps`` gravity-compensated physics steps (`PybulletRobot.step`; 1 ms steps by default,
see `PybulletConfig.timestep_s`). Everything that is not physics (action checks, the joint
target rate limiter, episode draws and bookkeeping, success / safety tests, observation,
`TaskState`, info) is the core's `safechem_core.tasks.batched_env.BatchedTaskEnv`, shared
with MuJoCo.

Readings: finger contacts are contacts of the object with the finger links (in PyBullet a
finger and its pad are one link; MuJoCo counts the pad geoms only); the wrist force/torque
is the wrist joint's reaction turned into the flange frame and moved to the flange origin.

One client per env keeps the envs fully independent (a masked reset or a diverging env never
touches another) and each env's trajectory independent of `n_envs`; ``bench/bench_sims.py``
measures it against one client holding all the robots (no faster at n_envs = 16).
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
from safechem_core.tasks.scenery import CAMERAS

from .config import PybulletConfig
from .scene import PybulletScene, build_scene

p = require("pybullet", "pybullet")

__all__ = ["PybulletTaskEnv"]


def _wxyz(q: Any) -> tuple[float, float, float, float]:
    x, y, z, w = q
    return (w, x, y, z)


class PybulletTaskEnv(BatchedTaskEnv):
    """`n_envs` environments of one task in PyBullet (see `TaskEnv` for the contract).

    Args:
        config: the settings (`PybulletConfig`: task, n_envs, seed, max_episode_steps,
            timestep_s, solver_iterations, rate_limit, render_width / render_height, camera);
            None: validated from `fields`. The model is their one source of defaults and
            bounds.
        description: robot description (None: FP3); an object, not a setting.
        **fields: the settings by name, e.g. ``PybulletTaskEnv(task="lift", n_envs=2)``.
    """

    simulator = "pybullet"

    def __init__(
        self,
        config: PybulletConfig | None = None,
        *,
        description: RobotDescription | None = None,
        **fields: Any,
    ) -> None:
        self.config: PybulletConfig = settings_model(
            PybulletConfig, config, fields, "PybulletTaskEnv"
        )
        cfg = self.config
        super().__init__(
            cfg.task,
            cfg.n_envs,
            cfg.seed,
            max_episode_steps=cfg.max_episode_steps,
            description=description,
            rate_limit=cfg.rate_limit,
        )
        timestep_s, solver_iterations, camera = cfg.timestep_s, cfg.solver_iterations, cfg.camera
        render_size = (cfg.render_width, cfg.render_height)
        if camera not in CAMERAS:
            raise SimulationError(
                f"camera {camera!r} is not in the scene; use one of {list(CAMERAS)}"
            )
        self.substeps = control_substeps(timestep_s)
        self.timestep_s = float(timestep_s)
        self._render_size = render_size
        self._camera = camera
        self.scenes: list[PybulletScene] = []
        try:
            for _ in range(self.n_envs):
                self.scenes.append(
                    build_scene(
                        self.spec,
                        self.description,
                        timestep_s=timestep_s,
                        solver_iterations=solver_iterations,
                    )
                )
        except BaseException:
            self._close()
            raise
        r0 = self.scenes[0].robot  # every env's robot has the same joint indices
        # one getJointStates call per read: the arm joints, the fingers, the wrist joint
        self._read_joints = [
            *r0.joint_indices.tolist(),
            *r0.finger_indices.tolist(),
            r0.wrist_joint_index,
        ]
        d = self.description
        c = float(np.cos(d.hand_rot_z))
        s = float(np.sin(d.hand_rot_z))
        # PyBullet reports the wrist joint's reaction in the hand frame (turned hand_rot_z about
        # the flange z), its torque about the hand's centre of mass (the hand's principal axes
        # are its frame's axes in the description); MuJoCo's sensor is at the flange origin
        self._hand_to_flange = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._hand_com = self._hand_to_flange @ np.asarray(d.hand.com, dtype=float)

    # ------------------------------------------------------------------ engine hooks
    def _reset_env(self, i: int, episode: Episode) -> None:
        sc = self.scenes[i]
        c = sc.client_id
        p.restoreState(stateId=sc.state_id, physicsClientId=c)
        sc.robot.reset(self.home, GRIPPER_OPEN_M)
        identity = (0.0, 0.0, 0.0, 1.0)
        p.resetBasePositionAndOrientation(
            sc.object_id, list(episode.object_start_m), identity, physicsClientId=c
        )
        p.resetBaseVelocity(sc.object_id, [0.0] * 3, [0.0] * 3, physicsClientId=c)
        p.resetBasePositionAndOrientation(
            sc.start_fixture_id, list(episode.start_fixture_m), identity, physicsClientId=c
        )
        if sc.goal_fixture_id >= 0 and episode.goal_fixture_m is not None:
            p.resetBasePositionAndOrientation(
                sc.goal_fixture_id, list(episode.goal_fixture_m), identity, physicsClientId=c
            )
        # contacts of the new layout, so the first read sees them (no time passes)
        p.performCollisionDetection(physicsClientId=c)

    def _control_step(self, targets: np.ndarray) -> None:
        n = self.substeps
        for sc, a in zip(self.scenes, targets):
            sc.robot.set_joint_targets(a[:7], float(a[7]))
            sc.robot.step(n)  # gravity-compensated physics steps

    def _read_env(self, i: int, raw: RawState) -> None:
        sc = self.scenes[i]
        r, c = sc.robot, sc.client_id
        states = p.getJointStates(r.body_id, self._read_joints, physicsClientId=c)
        raw.joint_pos[i] = [s[0] for s in states[:7]]
        raw.joint_vel[i] = [s[1] for s in states[:7]]
        raw.finger_pos[i] = [states[7][0], states[8][0]]
        wrench = np.asarray(states[9][2], dtype=float)
        force = self._hand_to_flange @ wrench[:3]
        raw.wrist_force[i] = force
        r_c = self._hand_com  # moment of the force about the flange origin: r_c x force
        raw.wrist_torque[i] = self._hand_to_flange @ wrench[3:] + (
            r_c[1] * force[2] - r_c[2] * force[1],
            r_c[2] * force[0] - r_c[0] * force[2],
            r_c[0] * force[1] - r_c[1] * force[0],
        )
        tcp = p.getLinkState(
            r.body_id, r.tcp_link_index, computeForwardKinematics=True, physicsClientId=c
        )
        raw.tcp_pos[i] = tcp[4]
        raw.tcp_quat[i] = _wxyz(tcp[5])
        pos, quat = p.getBasePositionAndOrientation(sc.object_id, physicsClientId=c)
        lin, ang = p.getBaseVelocity(sc.object_id, physicsClientId=c)
        raw.object_pos[i] = pos
        raw.object_quat[i] = _wxyz(quat)
        raw.object_linvel[i] = lin
        raw.object_angvel[i] = ang
        for k, link in enumerate(r.finger_indices.tolist()):
            raw.finger_contacts[i, k] = bool(
                p.getContactPoints(
                    bodyA=r.body_id, bodyB=sc.object_id, linkIndexA=link, physicsClientId=c
                )
            )

    def _render_env(self, i: int) -> np.ndarray:
        from .render import render_frame

        w, h = self._render_size
        return render_frame(self.scenes[i].client_id, self._camera, w, h)

    def _close(self) -> None:
        for sc in self.scenes:
            try:
                p.disconnect(physicsClientId=sc.client_id)
            except p.error:  # already gone
                pass
        self.scenes = []
