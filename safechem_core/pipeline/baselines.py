"""Trigger baselines for the evaluation sweep: a random trigger matched to the shield.

A shield that switches early in most episodes "succeeds" because the backup does the work; the
question is whether it switches at the RIGHT episodes and times. The matched random trigger
answers it: for each hybrid cell (one seed group of one (simulator, task, size, θ) row) it takes
the shield's own switch steps on those seeds, deals them out at random over the same seeds
(each to an episode that, run by the ensemble alone, is still going at that step) and runs the
same Shield with a switcher that fires at the assigned step whatever the variance says. Its
intervention rate and switch-time distribution therefore equal the shield's wherever such a
deal exists (both realised rates are reported side by side).

The hand-overs counted are all of them: the shield's switch steps include the ones its envelope
(or a fault) caused, and so do the random trigger's. When the random run's envelope hands over
an episode that had no switch of its own scheduled, one scheduled switch that has not fired yet
is withdrawn (an episode not started yet first, at random; else a running one), so the random
trigger does not get the envelope's hand-overs on top of the shield's count (until 2026-12-17
it did: in the cpu pick_place run, 20 of 150 episodes more than the shield).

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


def withdraw_seed(spec: dict[str, Any]) -> int:
    """The seed of a random-trigger cell's withdrawals (`ScheduledSwitcher.handed_over`): from
    its task, size, quantile and group, as the deal's, so a rerun draws the same."""
    key = ["withdraw", spec["task"], spec["size"], spec["quantile"], spec["group"]]
    return int(config_hash(key)[:15], 16)


class ScheduledSwitcher(Switcher):
    """Fires at a step fixed in advance per episode; ignores sigma2 (the random trigger).

    `assign(mask, seeds)` sets the switch step of the envs in `mask` from the schedule (seeds
    absent from it never switch). Latches. `score` is steps / assigned step (0 where never).
    """

    latch = True

    def __init__(self, schedule: dict[int, int], withdraw_seed: int | None = None) -> None:
        self.schedule = {int(k): int(v) for k, v in schedule.items()}
        self._pending = dict(self.schedule)  # seeds not started yet -> their switch step
        self._rng = np.random.default_rng(withdraw_seed)
        self.withdrawn = 0  # scheduled switches given up for another hand-over (`handed_over`)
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
            self._at[slot] = self._pending.pop(int(seed), -1)

    def handed_over(self, slots: np.ndarray) -> None:
        """The shield handed these envs over this step for a reason of its own (the envelope, a
        fault), not at their scheduled step: an env with no switch scheduled costs one that
        has not fired (a seed not started yet, at random, else a running env's), so the random
        trigger's hand-overs in all stay the shield's count; an env's own future step is used up.
        """
        for j in np.asarray(slots, dtype=np.int64):
            if self._switched[j]:
                continue
            if self._at[j] < 0:
                self._withdraw_one()
            self._at[j] = -1

    def _withdraw_one(self) -> None:
        waiting = sorted(s for s, step in self._pending.items() if step >= 0)
        if waiting:
            self._pending[waiting[int(self._rng.integers(len(waiting)))]] = -1
        else:
            running = np.flatnonzero((self._at >= 0) & ~self._switched)
            if running.size == 0:
                return  # nothing left to give up: the random run intervenes more (reported)
            self._at[running[int(self._rng.integers(running.size))]] = -1
        self.withdrawn += 1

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
    """A Shield whose `ScheduledSwitcher` learns each new episode's seed at its reset, and of
    every hand-over the shield made for a reason of its own (`ScheduledSwitcher.handed_over`).
    """

    def __init__(self, shield: Any, switcher: ScheduledSwitcher) -> None:
        super().__init__(shield)
        self.trigger = switcher
        self._seen = np.zeros(0, dtype=bool)

    def reset(
        self,
        n_envs: int | None = None,
        mask: np.ndarray | None = None,
        seeds: dict[int, int] | None = None,
    ) -> None:
        super().reset(n_envs=n_envs, mask=mask, seeds=seeds)
        if mask is None:
            self._seen = np.zeros(int(n_envs) if n_envs is not None else self._seen.size, bool)
        else:
            self._seen[np.asarray(mask, dtype=bool)] = False
        if seeds:
            self.trigger.assign(seeds)

    def step(self, obs: np.ndarray, state: TaskState) -> StepOut:
        out = super().step(obs, state)
        if out.switched is not None:
            new = np.asarray(out.switched, dtype=bool) & ~self._seen
            self._seen |= new
            self.trigger.handed_over(np.flatnonzero(new))
        return out
