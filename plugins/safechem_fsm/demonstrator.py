"""The scripted demonstrator (``fsm-demo``): the FSM's phases, faster, with human-like variation.

Per episode every env draws its own `Style` (approach azimuth and hand orientation, approach
height and stand-off, grasp point, carry height, speed) and adds small smooth joint noise
(an Ornstein-Uhlenbeck process, faded out in the precise phases). The style spreads are kept
narrow (`FsmDemoConfig`: the policy cannot observe them); the noise is DART-style by default:
the noisy target is executed, and `label_action` holds the clean target a recorder stores as
the demo's action, so the data shows how the expert corrects a perturbed state. All of it comes
from the demonstrator's own generators, re-seeded per episode by `reset`, so episodes are
reproducible.
"""

from __future__ import annotations

import numpy as np

from safechem_core.interfaces import BackupOutput, TaskState
from safechem_core.layout import CONTROL_DT_S
from safechem_core.tasks import TaskSpec

from . import phases as ph
from .config import FsmDemoConfig
from .fsm import FsmController
from .ik import CasadiIK
from .state import INFER


class FsmDemonstrator(FsmController):
    """The ``fsm-demo`` policy (a `BackupController`, so it can also take over mid-task).

    Args:
        config: `FsmDemoConfig`.
        ik: the IK solver (default: the process-wide CasADi solver).
    """

    config: FsmDemoConfig

    def __init__(self, config: FsmDemoConfig | None = None, ik: CasadiIK | None = None) -> None:
        self._episode = np.zeros(0, dtype=np.int64)
        self._rngs: list[np.random.Generator] = []
        self._explicit: dict[int, int] = {}
        super().__init__(config if config is not None else FsmDemoConfig(), ik)

    @classmethod
    def from_config(cls, cfg: FsmDemoConfig) -> FsmDemonstrator:  # type: ignore[override]
        return cls(cfg)

    def _alloc(self, n: int) -> None:
        super()._alloc(n)
        self._episode = np.full(n, -1, dtype=np.int64)
        self._rngs = [np.random.default_rng(0) for _ in range(n)]
        self._u = np.zeros((n, 8))
        self.noise = np.zeros((n, 7))
        self.noise_gain = np.zeros(n)
        self.label_action = np.zeros((n, 8))
        self._lag = np.full(n, -1, dtype=np.int64)  # -1: this episode's lag not drawn yet
        self._held_grip = np.zeros(n)
        self._last_grip = np.zeros(n)

    def seed_episodes(self, seeds: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Re-seed the envs in `mask` from explicit per-episode seeds `(n_envs,)` int.

        Env i then draws from ``SeedSequence(config.seed, spawn_key=(seeds[i],))`` — it does
        not depend on the env's slot, so a dataset does not depend on the batch size.
        """
        m = np.ones(self.n_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        seeds = np.asarray(seeds, dtype=np.int64)
        for i in np.flatnonzero(m).tolist():
            self._rngs[i] = np.random.default_rng(
                np.random.SeedSequence(self.config.seed, spawn_key=(int(seeds[i]),))
            )
            self._draw(i)

    def _restyle(self, mask: np.ndarray) -> None:
        for i in np.flatnonzero(mask).tolist():
            self._episode[i] += 1
            key = (int(i), int(self._episode[i]))
            self._rngs[i] = np.random.default_rng(
                np.random.SeedSequence(self.config.seed, spawn_key=key)
            )
            self._draw(i)

    def _draw(self, i: int) -> None:
        """Draw env `i`'s style for its next episode (fixed draw order: part of the contract)."""
        self._u[i] = self._rngs[i].uniform(-1.0, 1.0, size=8)
        self.noise[i] = 0.0
        self.noise_gain[i] = 0.0
        self._lag[i] = -1
        self._apply(i)

    def _on_task(self, spec: TaskSpec) -> None:
        for i in range(self.n_envs):  # the drawn numbers stay; their meaning depends on the grasp
            self._apply(i)

    def _apply(self, i: int) -> None:
        """Env `i`'s style from its drawn uniforms `u` (8 numbers in [-1, 1])."""
        c = self.config
        u = self._u[i]
        st = self.style
        spec = self._spec
        top = spec is not None and spec.grasp.kind == "top"
        st.yaw[i] = np.radians(c.yaw_deg) * u[0] * (2.0 if top else 1.0)
        st.pitch[i] = np.radians(c.side_pitch_deg + c.pitch_jitter_deg * u[1])
        st.flip[i] = bool(c.hand_flip and u[2] > 0.0)
        st.pre_dist[i] = c.pre_dist_m + c.standoff_jitter_m * u[3]
        st.pre_height[i] = max(0.0, c.pre_height_m + c.height_jitter_m * u[4])
        # a top grasp only goes higher: lower would bring the fingertips to the rack's top
        st.grasp_dz[i] = c.grasp_jitter_m * ((u[5] + 1.0) / 2.0 if top else u[5])
        st.carry_dz[i] = c.carry_jitter_m * (u[6] + 1.0) / 2.0
        st.speed[i] = c.speed
        self.speed_scale[i] = c.speed_factor * (1.0 + c.speed_jitter * u[7])

    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        """The FSM's action plus the noise; `label_action` `(n_envs, 8)` is what a demo records.

        With ``noise_label="clean"`` the label is the noise-free target (the executed action
        carries the noise); with ``"executed"`` it is the action itself.
        """
        out = super().act(state, obs, mask)
        label = out.action.copy()
        active = np.ones(self.n_envs, dtype=bool) if mask is None else np.asarray(mask, bool)
        if self.config.noise_label == "clean":
            driven = ~(~active & (self.phase == INFER))  # idle rows hold the measured joints
            clean = np.clip(self.q_cmd, self._lower, self._upper)
            label[driven, :7] = clean[driven]
        self._late_release(out.action, active)
        self.label_action = label
        return out

    def _late_release(self, action: np.ndarray, active: np.ndarray) -> None:
        """Keep the gripper closed for the episode's drawn lag after the release begins
        (`FsmDemoConfig.release_lag_steps`); `action` is changed in place, the label is not.

        The lag is drawn from the env's generator when its release first begins, so episodes
        without a release (lift) draw exactly what they drew before."""
        n_max = self.config.release_lag_steps
        if n_max > 0:
            releasing = active & (self.phase == ph.PHASE_ID["release"])
            for i in np.flatnonzero(releasing).tolist():
                if self._lag[i] < 0:
                    self._lag[i] = int(self._rngs[i].integers(0, n_max + 1))
                    self._held_grip[i] = self._last_grip[i]
                if self._lag[i] > 0:
                    action[i, 7] = self._held_grip[i]
                    self._lag[i] -= 1
        self._last_grip = np.where(active, action[:, 7], self._last_grip)

    def _output_q(self, active: np.ndarray) -> np.ndarray:
        c = self.config
        if c.noise_rad <= 0.0:
            return self.q_cmd
        a = float(np.exp(-CONTROL_DT_S / c.noise_corr_s))
        gain = np.array([self._noise_target(ph.PHASES[p]) for p in self.phase])
        for i in np.flatnonzero(active).tolist():
            xi = self._rngs[i].standard_normal(7)
            self.noise[i] = a * self.noise[i] + np.sqrt(1.0 - a * a) * c.noise_rad * xi
        self.noise_gain = np.where(
            active, self.noise_gain + 0.1 * (gain - self.noise_gain), self.noise_gain
        )
        return self.q_cmd + self.noise_gain[:, None] * self.noise

    def _noise_target(self, phase: str) -> float:
        """The gain the noise fades towards in `phase`: 1 in free motion, 0 in the precise
        phases and at rest, `FsmDemoConfig.placing_noise` while a held object is lowered."""
        if phase == "lower":
            return self.config.placing_noise
        if phase in ph.PRECISE or phase in ("hold", "done", "hold_goal"):
            return 0.0
        return 1.0
