"""The batched episode loop every pipeline stage shares.

`run_episodes` steps `n_envs` environments together, one policy call per control step for all
of them. An env whose episode ends is reset on its own (masked reset) and refilled with the next
episode until every requested seed has run. Episode i always uses its own seed; with a simulator
that supports per-env seeds (`TaskEnv.seeds_per_env`) an episode is the same whatever slot it
runs in, so results do not depend on `n_envs`.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..datasets.states import STATE_DIM, state_rows
from ..errors import SimulationError
from ..interfaces import BackupController, TaskEnv, TaskState, UncertaintyEstimator
from ..layout import ACTION_DIM, OBS_DIM


@dataclass
class StepOut:
    """A policy's action and diagnostics for one step (`n` envs).

    Attributes:
        action: `(n, 8)`.
        sigma2: `(n, A)` ensemble variance or None (no ensemble ran).
        member_actions: `(M, n, 8)` or None.
        switched: `(n,)` bool, under backup control; switch_step: `(n,)` int, -1 if not.
        fault: per env, None or what handed over.
    """

    action: np.ndarray
    sigma2: np.ndarray | None = None
    member_actions: np.ndarray | None = None
    switched: np.ndarray | None = None
    switch_step: np.ndarray | None = None
    fault: list[str | None] | None = None


class Policy(Protocol):
    """What `run_episodes` drives: an ensemble alone, a Shield, or a backup alone.

    `step(obs, state)` takes its arguments in `Shield.step`'s order (observation first); a
    `BackupController`'s `act(state, obs, mask)` is the other way round, which is why this
    method is no longer called `act` (deprecated alias on the classes here; a policy of your
    own that has only ``act(obs, state)`` still runs, with a `DeprecationWarning`).
    """

    #: seconds spent in the estimator so far (0 for a policy without one)
    estimator_s: float

    def reset(
        self,
        n_envs: int | None = None,
        mask: np.ndarray | None = None,
        seeds: dict[int, int] | None = None,
    ) -> None:
        """Start episodes: all envs, or those in `mask`; `seeds` maps each starting slot to
        its episode seed (policies whose behaviour is fixed per episode in advance use it)."""

    def step(self, obs: np.ndarray, state: TaskState) -> StepOut: ...


@dataclass
class Timings:
    """Wall time by part of the loop (s)."""

    policy_s: float = 0.0
    estimator_s: float = 0.0
    physics_s: float = 0.0
    reset_s: float = 0.0
    other_s: float = 0.0
    steps: int = 0

    def add(self, other: Timings) -> None:
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(self, name) + getattr(other, name))


class _ActAlias:
    """``act(obs, state)``: the name `step` had before (deprecated; `act` is the backup's,
    ``act(state, obs, mask)``)."""

    def step(self, obs: np.ndarray, state: TaskState) -> StepOut:
        raise NotImplementedError

    def act(self, obs: np.ndarray, state: TaskState) -> StepOut:
        warnings.warn(_ACT_DEPRECATED.format(type(self).__name__), DeprecationWarning, stacklevel=2)
        return self.step(obs, state)


class _Wrapping(_ActAlias):
    """A policy over one component (`_inner`: the estimator, the Shield or the backup) whose
    `reset` starts that component's episodes; per-episode seeds are not needed by any."""

    _inner: Any

    def reset(
        self,
        n_envs: int | None = None,
        mask: np.ndarray | None = None,
        seeds: dict[int, int] | None = None,
    ) -> None:
        self._inner.reset(n_envs=n_envs, mask=mask)


_ACT_DEPRECATED = (
    "{}.act(obs, state) is deprecated; call step(obs, state) (same arguments, same result): "
    "`act` is the backup controller's act(state, obs, mask), whose order is the reverse"
)


class EnsemblePolicy(_Wrapping):
    """The ensemble acting alone (no intervention): its mean action every step."""

    def __init__(self, estimator: UncertaintyEstimator) -> None:
        self.estimator = self._inner = estimator
        self.estimator_s = 0.0

    def step(self, obs: np.ndarray, state: TaskState) -> StepOut:
        t0 = time.perf_counter()
        out = self.estimator.predict(obs)
        self.estimator_s += time.perf_counter() - t0
        return StepOut(
            np.asarray(out.action), np.asarray(out.sigma2), np.asarray(out.member_actions)
        )


class ShieldPolicy(_Wrapping):
    """The Shield (estimator + switcher + backup)."""

    def __init__(self, shield: Any) -> None:
        self.shield = self._inner = shield
        self.estimator_s = 0.0

    def step(self, obs: np.ndarray, state: TaskState) -> StepOut:
        action, info = self.shield.step(obs, state)
        self.estimator_s += info.estimator_time_s
        return StepOut(
            action, info.sigma2, info.member_actions, info.switched, info.switch_step, info.fault
        )


class BackupPolicy(_Wrapping):
    """The backup controller alone, from the first step (the baseline row)."""

    def __init__(self, backup: BackupController) -> None:
        self.backup = self._inner = backup
        self.estimator_s = 0.0

    def step(self, obs: np.ndarray, state: TaskState) -> StepOut:
        out = self.backup.act(state, obs, np.ones(state.n_envs, dtype=bool))
        n = state.n_envs
        return StepOut(
            np.asarray(out.action), switched=np.ones(n, bool), switch_step=np.zeros(n, np.int64)
        )


@dataclass
class EpisodeResult:
    """One finished episode.

    Attributes:
        seed: its seed; success / violation_kind / length: outcome (length in control steps).
        switched, switch_step: whether and when (step index, -1: never) the backup took over.
        obs `(T, 29)`, actions `(T, 8)`, sigma2 `(T, A)`, member_actions `(T, M, 8)`,
        rewards `(T,)`, states `(T, 40)` (`safechem_core.datasets.states`): per-step records
        (None unless recorded).
    """

    seed: int
    success: bool
    violation_kind: str | None
    length: int
    switched: bool = False
    switch_step: int = -1
    fault: str | None = None
    obs: np.ndarray | None = None
    actions: np.ndarray | None = None
    sigma2: np.ndarray | None = None
    member_actions: np.ndarray | None = None
    rewards: np.ndarray | None = None
    states: np.ndarray | None = None


@dataclass
class _Slot:
    episode: int = -1  # index into seeds, -1: idle
    steps: int = 0
    obs: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    sigma2: list[np.ndarray] = field(default_factory=list)
    members: list[np.ndarray] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    trace: list[np.ndarray] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)

    def clear(self) -> None:
        self.steps = 0
        for name in ("obs", "actions", "sigma2", "members", "rewards", "trace", "states"):
            getattr(self, name).clear()


def reset_slots(env: TaskEnv, seeds_by_slot: dict[int, int]) -> np.ndarray:
    """Reset the given slots, each from its own episode seed; return the batch's obs `(n, 29)`.

    With `env.seeds_per_env` one call does it (the episode does not depend on the slot);
    otherwise one masked reset per slot (the episode is the seed's draw for that slot).
    """
    n = env.n_envs
    mask = np.zeros(n, dtype=bool)
    mask[list(seeds_by_slot)] = True
    if env.seeds_per_env:
        seeds = np.zeros(n, dtype=np.int64)
        for j, s in seeds_by_slot.items():
            seeds[j] = s
        batch_obs, _ = env.reset(seed=seeds, mask=None if mask.all() else mask)
        return np.asarray(batch_obs)
    last: Any = None
    if mask.all() and n > 1:  # simulators may insist that the first reset covers every env
        env.reset(seed=int(next(iter(seeds_by_slot.values()))))
    for j, s in seeds_by_slot.items():
        one = np.zeros(n, dtype=bool)
        one[j] = True
        last, _ = env.reset(seed=int(s), mask=None if n == 1 else one)
    return np.asarray(last)


def _step_of(policy: Policy) -> Callable[[np.ndarray, TaskState], StepOut]:
    """`policy.step`; for a policy written against the old protocol (only ``act(obs,
    state)``), its `act`, with a `DeprecationWarning`."""
    if isinstance(policy, _ActAlias) and type(policy).act is not _ActAlias.act:
        # a subclass of the classes here that overrides the old name: its override runs
        warnings.warn(
            _ACT_DEPRECATED.format(type(policy).__name__), DeprecationWarning, stacklevel=3
        )
        return policy.act
    if hasattr(policy, "step"):
        return policy.step
    legacy: Any = policy
    if not hasattr(legacy, "act"):
        raise TypeError(
            f"{type(policy).__name__} has no step(obs, state) method: run_episodes drives "
            "a Policy (see safechem_core.pipeline.runner.Policy)"
        )
    warnings.warn(_ACT_DEPRECATED.format(type(policy).__name__), DeprecationWarning, stacklevel=3)
    step: Callable[[np.ndarray, TaskState], StepOut] = legacy.act
    return step


def run_episodes(
    env: TaskEnv,
    policy: Policy,
    seeds: Sequence[int],
    *,
    record: bool = False,
    trace_seeds: Sequence[int] = (),
    progress: Any = None,
    timings: Timings | None = None,
) -> list[EpisodeResult]:
    """Run one episode per seed on `env` (all its envs stepped together).

    Args:
        env: the batch of `n_envs` environments.
        policy: see `Policy`.
        seeds: episode seeds, in order; the results come back in the same order.
        record: keep the per-step obs, actions, sigma2, member actions and rewards.
        trace_seeds: seeds whose `sigma2` is kept even without `record` (for figures).
        progress: optional callable `(n_done)` after each finished episode.
        timings: accumulates wall time by part.

    Returns:
        One `EpisodeResult` per seed.
    """
    n = env.n_envs
    tm = timings if timings is not None else Timings()
    run = _Run(seeds, [_Slot() for _ in range(n)], record, {int(s) for s in trace_seeds}, progress)
    first = {j: run.assign_next(s) for j, s in enumerate(run.slots)}
    t0 = time.perf_counter()
    obs = reset_slots(env, first)
    policy.reset(n_envs=n, seeds=first)
    tm.reset_s += time.perf_counter() - t0
    est0 = policy.estimator_s
    step = _step_of(policy)
    while any(s.episode >= 0 for s in run.slots):
        t1 = time.perf_counter()
        state = env.task_state()
        out = step(obs, state)
        t2 = time.perf_counter()
        action = run.hold_idle(np.asarray(out.action, dtype=np.float64), state)
        run.record_step(obs, action, out, state)
        t3 = time.perf_counter()
        try:
            obs, reward, terminated, truncated, info = env.step(action)
        except Exception as exc:  # the simulator failed: fault these episodes, go on
            obs = run.fault(env, policy, out, f"simulator raised {type(exc).__name__}: {exc}")
            continue
        t4 = time.perf_counter()
        refill = run.end_step(out, reward, terminated, truncated, info)
        t5 = time.perf_counter()
        if refill:
            obs = reset_slots(env, refill)
            mask = np.zeros(n, dtype=bool)
            mask[list(refill)] = True
            policy.reset(mask=mask, seeds=refill)
        t6 = time.perf_counter()
        tm.policy_s += t2 - t1
        tm.physics_s += t4 - t3
        tm.reset_s += t6 - t5
        tm.other_s += (t3 - t2) + (t5 - t4)
        tm.steps += 1
    tm.estimator_s += policy.estimator_s - est0
    assert all(r is not None for r in run.results)
    return [r for r in run.results if r is not None]


def run_in(
    simulator: str,
    task: str,
    policy: Policy,
    seeds: Sequence[int],
    *,
    n_envs: int = 16,
    record: bool = False,
    **env_config: Any,
) -> list[EpisodeResult]:
    """`run_episodes` on a new `make_env(simulator, task, ...)` of at most `n_envs` envs (no
    more than there are seeds), closed afterwards whatever happens."""
    from .. import make_env

    env = make_env(simulator, task, n_envs=max(1, min(n_envs, len(seeds))), **env_config)
    try:
        return run_episodes(env, policy, list(seeds), record=record)
    finally:
        env.close()


@dataclass
class _Run:
    """The bookkeeping of one `run_episodes` call: which slot runs which episode, what each
    records, and the results in seed order."""

    seeds: Sequence[int]
    slots: list[_Slot]
    record: bool
    traced: set[int]
    progress: Any
    results: list[EpisodeResult | None] = field(default_factory=list)
    next_ep: int = 0
    done_count: int = 0

    def __post_init__(self) -> None:
        self.results = [None] * len(self.seeds)

    def assign_next(self, s: _Slot) -> int:
        """Give slot `s` the next episode (idle when none is left); the seed to reset it with."""
        self.next_ep = _assign_next(s, self.next_ep, len(self.seeds))
        return _slot_seed(s, self.seeds)

    def hold_idle(self, action: np.ndarray, state: TaskState) -> np.ndarray:
        """`action` `(n, 8)` with idle slots holding where they are (a copy if any is idle)."""
        idle = np.array([s.episode < 0 for s in self.slots])
        if idle.any():
            action = action.copy()
            action[idle, :7] = state.joint_pos[idle]
            action[idle, 7] = state.finger_pos[idle].sum(axis=1)
        return action

    def record_step(
        self, obs: np.ndarray, action: np.ndarray, out: StepOut, state: TaskState
    ) -> None:
        """Keep this step's records in each running slot (sigma2 only for traced seeds
        unless recording)."""
        record, slots, seeds = self.record, self.slots, self.seeds
        rows = _state_rows(state, action, slots, seeds) if record else np.empty((len(slots), 0))
        for j, s in enumerate(slots):
            if s.episode < 0:
                continue
            if record:
                s.obs.append(obs[j].copy())
                s.actions.append(action[j].copy())
                s.states.append(rows[j])
                if out.sigma2 is not None:
                    s.sigma2.append(np.asarray(out.sigma2[j]).copy())
                if out.member_actions is not None:
                    s.members.append(np.asarray(out.member_actions[:, j]).copy())
            elif out.sigma2 is not None and int(seeds[s.episode]) in self.traced:
                s.trace.append(np.asarray(out.sigma2[j]).copy())

    def end_step(
        self,
        out: StepOut,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        info: dict[str, Any],
    ) -> dict[int, int]:
        """Count the step in each running slot and finish the episodes that ended; the slots
        to refill, with their next episode's seed."""
        n = len(self.slots)
        success = np.asarray(info.get("success", np.zeros(n, bool)), dtype=bool)
        violation = np.asarray(info.get("safety_violation", np.zeros(n, bool)), dtype=bool)
        kinds = list(info.get("violation_kind", [None] * n))
        done = np.asarray(terminated, bool) | np.asarray(truncated, bool) | success | violation
        refill: dict[int, int] = {}
        for j, s in enumerate(self.slots):
            if s.episode < 0:
                continue
            s.steps += 1
            if self.record:
                s.rewards.append(float(reward[j]))
            if not done[j]:
                continue
            ep = s.episode
            self.results[ep] = _finish(
                s,
                int(self.seeds[ep]),
                bool(success[j]),
                (kinds[j] or "violation") if violation[j] else None,
                s.steps,
                out,
                j,
                self.record,
            )
            self.done_count += 1
            if self.progress is not None:
                self.progress(self.done_count)
            s.clear()
            seed = self.assign_next(s)
            if s.episode >= 0:
                refill[j] = seed
        return refill

    def fault(self, env: TaskEnv, policy: Policy, out: StepOut, reason: str) -> np.ndarray:
        """The simulator raised: fault every running episode, refill every slot; the obs."""
        obs, self.next_ep = _fault_running(
            env,
            policy,
            self.slots,
            self.seeds,
            self.results,
            self.next_ep,
            out,
            reason,
            self.record,
        )
        self.done_count = sum(r is not None for r in self.results)
        if self.progress is not None:
            self.progress(self.done_count)
        return obs


def _state_rows(
    state: TaskState, action: np.ndarray, slots: list[_Slot], seeds: Sequence[int]
) -> np.ndarray:
    """`(n, 40)` states rows of this step (an idle slot's seed column is -1)."""
    episode_seed = np.array([int(seeds[s.episode]) if s.episode >= 0 else -1 for s in slots])
    return state_rows(state, action, episode_seed, np.arange(len(slots)))


def _assign_next(s: _Slot, next_ep: int, n_episodes: int) -> int:
    """Give slot `s` the next episode, or make it idle when none is left; the new next_ep."""
    if next_ep < n_episodes:
        s.episode = next_ep
        return next_ep + 1
    s.episode = -1
    return next_ep


def _slot_seed(s: _Slot, seeds: Sequence[int]) -> int:
    """The seed slot `s` is reset with: its episode's, or for an idle slot the last seed (an
    idle slot's steps are ignored)."""
    return int(seeds[s.episode] if s.episode >= 0 else seeds[-1])


def _fault_running(
    env: TaskEnv,
    policy: Policy,
    slots: list[_Slot],
    seeds: Sequence[int],
    results: list[EpisodeResult | None],
    next_ep: int,
    out: StepOut,
    reason: str,
    record: bool,
) -> tuple[np.ndarray, int]:
    """Record every running episode as faulted (not a success), then refill every slot.

    The whole batch is reset because a raising engine leaves no env's state trustworthy.
    A reset that fails too ends the run with a `SimulationError` naming both faults.
    """
    refill: dict[int, int] = {}
    for j, s in enumerate(slots):
        if s.episode >= 0:
            for name in ("obs", "actions", "sigma2", "members", "trace", "states"):
                del getattr(s, name)[s.steps :]  # the failed step has no outcome: keep the rest
            res = _finish(s, int(seeds[s.episode]), False, None, s.steps, out, j, record)
            res.fault = reason
            results[s.episode] = res
            s.clear()
        next_ep = _assign_next(s, next_ep, len(seeds))
        refill[j] = _slot_seed(s, seeds)
    try:
        obs = reset_slots(env, refill)
        policy.reset(n_envs=env.n_envs, seeds=refill)
    except Exception as exc:
        raise SimulationError(
            f"{reason}; resetting the envs afterwards failed too ({type(exc).__name__}: {exc})"
        ) from exc
    return obs, next_ep


def _finish(
    s: _Slot,
    seed: int,
    success: bool,
    kind: str | None,
    length: int,
    out: StepOut,
    j: int,
    record: bool,
) -> EpisodeResult:
    switched = bool(out.switched[j]) if out.switched is not None else False
    switch_step = int(out.switch_step[j]) if out.switch_step is not None else -1
    fault = out.fault[j] if out.fault is not None else None
    res = EpisodeResult(seed, success, kind, length, switched, switch_step, fault)
    if record:
        t = len(s.actions)
        res.obs = np.asarray(s.obs, dtype=np.float64).reshape(t, OBS_DIM)
        res.actions = np.asarray(s.actions).reshape(t, ACTION_DIM)
        res.rewards = np.asarray(s.rewards)
        res.states = np.asarray(s.states, dtype=np.float64).reshape(t, STATE_DIM)
        if s.sigma2:
            res.sigma2 = np.asarray(s.sigma2)
        if s.members:
            res.member_actions = np.asarray(s.members)
    elif s.trace:
        res.sigma2 = np.asarray(s.trace)
    return res
