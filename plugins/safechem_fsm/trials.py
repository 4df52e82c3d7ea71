"""Trials of a backup in a simulator: from reset, and taking over from a perturbed episode.

Used by the tests and by ``bench/bench_fsm.py``; each returns plain counts so that a report
can quote them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safechem_core.interfaces import BackupController, TaskEnv, TaskState
from safechem_core.robot.rotations import tilt_angle


@dataclass
class TrialCounts:
    """Outcome counts of a batch of episodes.

    Attributes:
        episodes: episodes run (for takeover: those still running at the handover).
        success: episodes that succeeded.
        violations: episodes with a safety violation (for takeover: after the handover).
        unrecoverable: takeover only: episodes the backup declared unrecoverable.
        caused: takeover only: violations in episodes where none was under way at the
            handover (object tilted > 10 deg, moving > 0.1 m/s, or loose in the air).
        success_recoverable: takeover only: successes among the others.
        steps: control steps of each successful episode (from reset).
        kinds: violation kind -> count.
        reasons: unrecoverable reason -> count.
    """

    episodes: int = 0
    success: int = 0
    violations: int = 0
    unrecoverable: int = 0
    caused: int = 0
    success_recoverable: int = 0
    steps: list[int] = field(default_factory=list)
    kinds: dict[str, int] = field(default_factory=dict)
    reasons: dict[str, int] = field(default_factory=dict)

    @property
    def recoverable(self) -> int:
        return self.episodes - self.unrecoverable

    def as_dict(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "success": self.success,
            "violations": self.violations,
            "unrecoverable": self.unrecoverable,
            "caused": self.caused,
            "success_recoverable": self.success_recoverable,
            "mean_steps": float(np.mean(self.steps)) if self.steps else None,
            "kinds": dict(self.kinds),
            "reasons": dict(self.reasons),
        }


def _bump(d: dict[str, int], key: str) -> None:
    d[key] = d.get(key, 0) + 1


def run_from_reset(
    env: TaskEnv, backup: BackupController, n_episodes: int, seed: int
) -> TrialCounts:
    """`n_episodes` episodes (in batches of ``env.n_envs``) driven by `backup` alone."""
    counts = TrialCounts()
    batch = 0
    while counts.episodes < n_episodes:
        obs, _ = env.reset(seed=seed + batch)
        batch += 1
        backup.reset(n_envs=env.n_envs)
        alive = np.ones(env.n_envs, dtype=bool)
        alive[max(0, n_episodes - counts.episodes) :] = False
        running = alive.copy()
        t = 0
        while running.any():
            out = backup.act(env.task_state(), obs, running)
            obs, _, term, trunc, info = env.step(out.action)
            t += 1
            fin = running & (info["success"] | info["safety_violation"] | term | trunc)
            for i in np.flatnonzero(fin):
                counts.episodes += 1
                if info["safety_violation"][i]:
                    counts.violations += 1
                    _bump(counts.kinds, str(info["violation_kind"][i]))
                elif info["success"][i]:
                    counts.success += 1
                    counts.steps.append(t)
            running &= ~fin
    return counts


def _violation_under_way(state: TaskState) -> np.ndarray:
    """`(n,)` a drop or tilt is already happening: tilted > 10 deg, moving > 0.1 m/s, or
    neither grasped nor resting (in the air)."""
    tilt = np.degrees(tilt_angle(state.object_quat))
    speed = np.linalg.norm(state.object_linvel, axis=1)
    above = state.extras.get("height_above_support_m")
    loose = ~np.asarray(state.grasped, dtype=bool)
    if above is not None:
        loose &= np.asarray(above) > 0.01
    else:
        loose &= False
    return (tilt > 10.0) | (speed > 0.1) | loose


def run_takeover(
    env: TaskEnv,
    perturber: BackupController,
    backup: BackupController,
    n_episodes: int,
    seed: int,
    *,
    min_steps: int = 10,
    max_steps: int = 250,
    noise_rad: float = 0.0,
) -> TrialCounts:
    """Perturb each episode for a random number of steps, then hand it to `backup`.

    The perturbing controller (e.g. the demonstrator) drives each env for a number of steps
    drawn uniformly in ``[min_steps, max_steps]``; with ``noise_rad`` a smooth random joint
    offset (an Ornstein-Uhlenbeck process of that size, 0.3 s correlation) is added to its
    targets, and the gripper command is flipped at random with probability 1 % per step.
    Then `backup.reset(mask=...)` hands the env over and the backup acts until the episode
    ends. Episodes that ended before their handover are not counted.
    """
    counts = TrialCounts()
    rng = np.random.default_rng(seed)
    batch = 0
    n = env.n_envs
    a_ou = float(np.exp(-env.control_dt_s / 0.3))
    lo, hi = np.asarray(env.action_low), np.asarray(env.action_high)
    while counts.episodes < n_episodes:
        obs, _ = env.reset(seed=seed + 1000 + batch)
        batch += 1
        perturber.reset(n_envs=n)
        backup.reset(n_envs=n)
        handover = rng.integers(min_steps, max_steps + 1, size=n)
        offset = np.zeros((n, 7))
        flip = np.zeros(n, dtype=bool)
        running = np.ones(n, dtype=bool)
        taken = np.zeros(n, dtype=bool)
        declared = np.zeros(n, dtype=bool)
        underway = np.zeros(n, dtype=bool)
        t = 0
        while running.any():
            newly = running & ~taken & (handover <= t)
            state = env.task_state()
            if newly.any():
                backup.reset(mask=newly)
                taken |= newly
                underway |= newly & _violation_under_way(state)
            action = perturber.act(state, obs, running & ~taken).action.copy()
            offset = a_ou * offset + np.sqrt(1 - a_ou**2) * noise_rad * rng.standard_normal((n, 7))
            flip ^= rng.random(n) < (0.01 if noise_rad > 0 else 0.0)
            action[:, :7] += offset
            action[flip, 7] = np.where(action[flip, 7] > 0.04, 0.0, 0.08)
            if taken.any():
                out = backup.act(state, obs, running & taken)
                action[taken] = out.action[taken]
                for i in np.flatnonzero(running & taken & ~declared):
                    if out.unrecoverable[i] is not None:
                        declared[i] = True
                        _bump(counts.reasons, str(out.unrecoverable[i]).split(" (")[0])
            obs, _, term, trunc, info = env.step(np.clip(action, lo, hi))
            t += 1
            fin = running & (info["success"] | info["safety_violation"] | term | trunc)
            for i in np.flatnonzero(fin):
                if not taken[i]:
                    continue  # ended before the handover: not a takeover trial
                counts.episodes += 1
                counts.unrecoverable += int(declared[i])
                if info["safety_violation"][i]:
                    counts.violations += 1
                    counts.caused += int(not underway[i])
                    _bump(counts.kinds, str(info["violation_kind"][i]))
                elif info["success"][i]:
                    counts.success += 1
                    counts.success_recoverable += int(not declared[i])
                    counts.steps.append(t)
            running &= ~fin
    return counts
