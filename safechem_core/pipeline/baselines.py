"""Trigger baselines for the evaluation sweep: a random trigger matched to the shield.

A shield that switches early in most episodes "succeeds" because the backup does the work; the
question is whether it switches at the RIGHT episodes and times. The matched random trigger
answers it: for each hybrid cell (one seed group of one (simulator, task, size, θ) row) it takes
the shield's own switch steps on those seeds, deals them out at random over the same seeds
(each to an episode that, run by the ensemble alone, is still going at that step) and runs the
same Shield with a switcher that fires at the assigned step whatever the variance says. Its
intervention rate and switch-time distribution therefore equal the shield's wherever such a
deal exists (both realised rates are reported side by side).

The other baseline rows live in the sweep itself: the ensemble alone (never switch), the backup
alone (always), and the ``progress`` switcher (a progress timeout).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConfigError
from ..interfaces import SwitchDecision, Switcher, TaskState
from .config import CellResult, config_hash
from .runner import ShieldPolicy, StepOut


def matched_schedule(
    hybrid: CellResult, alone_length: dict[int, int] | None = None
) -> dict[int, int]:
    """Seed -> switch step (-1: never): the hybrid cell's switch steps dealt out at random.

    Without `alone_length` the steps are permuted over the seeds. With it (seed -> length of
    that seed's ensemble-alone episode, which the random trigger follows until it switches),
    each switch step goes to a random seed whose episode is still running then, latest steps
    first, so the random trigger intervenes as often as the shield did whenever that is
    possible. The draw is seeded from the task, size, θ and group (not the simulator), so a
    rerun and every simulator of a comparison get the same one.
    """
    steps = np.asarray(hybrid.switch_step, dtype=np.int64)
    key = [hybrid.task, hybrid.size, hybrid.quantile, hybrid.group, len(hybrid.seeds)]
    rng = np.random.default_rng(int(config_hash(key)[:15], 16))
    seeds = [int(x) for x in hybrid.seeds]
    if alone_length is None:
        perm = rng.permutation(steps.size)
        return {s: int(steps[perm[i]]) for i, s in enumerate(seeds)}
    out = {s: -1 for s in seeds}
    free = list(seeds)
    for step in sorted((int(x) for x in steps if x >= 0), reverse=True):
        fits = [s for s in free if alone_length.get(s, 0) > step]
        pool = fits or free  # none still running: it cannot intervene, as with the shield's
        pick = pool[int(rng.integers(len(pool)))]
        out[pick] = step
        free.remove(pick)
    return out


class ScheduledSwitcher(Switcher):
    """Fires at a step fixed in advance per episode; ignores sigma2 (the random trigger).

    `assign(mask, seeds)` sets the switch step of the envs in `mask` from the schedule (seeds
    absent from it never switch). Latches. `score` is steps / assigned step (0 where never).
    """

    latch = True

    def __init__(self, schedule: dict[int, int]) -> None:
        self.schedule = {int(k): int(v) for k, v in schedule.items()}
        self._at = np.zeros(0, dtype=np.int64)
        self._steps = np.zeros(0, dtype=np.int64)
        self._switched = np.zeros(0, dtype=bool)

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        if mask is None:
            n = int(n_envs) if n_envs is not None else self._steps.size
            self._at = np.full(n, -1, dtype=np.int64)
            self._steps = np.zeros(n, dtype=np.int64)
            self._switched = np.zeros(n, dtype=bool)
            return
        m = np.asarray(mask, dtype=bool)
        if m.shape != self._steps.shape:
            raise ConfigError(f"reset mask has shape {m.shape}, expected {self._steps.shape}")
        self._at[m] = -1
        self._steps[m] = 0
        self._switched[m] = False

    def assign(self, seeds_by_slot: dict[int, int]) -> None:
        """The envs (slots) that start an episode with these seeds get its switch step."""
        for slot, seed in seeds_by_slot.items():
            self._at[slot] = self.schedule.get(int(seed), -1)

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        n, a = np.shape(sigma2)
        due = (self._at >= 0) & (self._steps >= self._at)
        self._switched |= due
        with np.errstate(divide="ignore", invalid="ignore"):
            score = np.where(self._at >= 0, (self._steps + 1) / np.maximum(self._at + 1, 1), 0.0)
        self._steps += 1
        return SwitchDecision(
            flagged=np.zeros((n, a), dtype=bool),
            counts=np.zeros((n, a), dtype=np.int64),
            switch=self._switched.copy(),
            score=score,
        )


class TriggerPolicy(ShieldPolicy):
    """A Shield whose `ScheduledSwitcher` learns each new episode's seed at its reset."""

    def __init__(self, shield: Any, switcher: ScheduledSwitcher) -> None:
        super().__init__(shield)
        self.trigger = switcher

    def reset(
        self,
        n_envs: int | None = None,
        mask: np.ndarray | None = None,
        seeds: dict[int, int] | None = None,
    ) -> None:
        super().reset(n_envs=n_envs, mask=mask, seeds=seeds)
        if seeds:
            self.trigger.assign(seeds)

    def step(self, obs: np.ndarray, state: TaskState) -> StepOut:
        return super().step(obs, state)
