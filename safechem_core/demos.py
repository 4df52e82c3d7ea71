"""Demonstration collection: run a policy on a `TaskEnv`, keep the successes, write robomimic HDF5.

The policy is anything with the `BackupController` calling convention (``reset(n_envs=...)``,
``act(state, obs, mask) -> BackupOutput``), built from the plugin registry by name (default the
scripted demonstrator ``fsm-demo``) so that worker processes can build their own copy.

Seeding (what makes a file reproducible): episode ``e`` (0, 1, 2, ... in attempt order) has the
episode seed ``s_e = SeedSequence(seed, spawn_key=(e,)).generate_state(1)[0]``. Episodes run in
chunks of ``n_envs``; chunk ``c`` holds episodes ``c·n_envs ... c·n_envs + n_envs - 1``.

* If the simulator has ``seeds_per_env`` the chunk is reset with the array of its episodes'
  seeds, so every episode depends on its own seed only: the file does not depend on
  ``workers`` or ``n_envs``. Replay: a 1-env simulator reset with ``seed=s_e``.
* Otherwise the chunk is reset with the chunk seed ``SeedSequence(seed, spawn_key=(c,))``
  (an int) and env ``i`` of the chunk is the episode: the file does not depend on ``workers``
  but does on ``n_envs``. Replay: an ``n_envs`` simulator reset with the chunk seed, the demo's
  actions in row ``env_index``.

Policies with ``seed_episodes(seeds, mask)`` (the demonstrator) are re-seeded with ``s_e``.

``hold_steps`` (default `DEFAULT_HOLD_STEPS`) keeps recording an episode that far past its
first success step, the demonstrator holding the object at the goal; it is kept only if the
success condition still holds then. A policy learned from such demos sees how to arrive and
stop at the goal (episodes that stop at the first success step never show it).
The first ``n`` successful episodes in attempt order are written, whatever the worker count.

What a demo stores beyond robomimic's required keys:

* ``states`` `(T, 40)` per step, before the action: episode seed, env index, control step,
  joint_pos 7, joint_vel 7, finger_pos 2, object_pos 3, object_quat 4 (w, x, y, z),
  object_linvel 3, object_angvel 3, and the action the simulator executed 8
  (`STATE_COLUMNS`): ``actions`` holds the policy's label, which for a DART-style
  demonstrator is the clean target while the executed one carried noise (``replay_demo``
  replays the executed column);
* ``data.attrs["env_args"]`` (JSON): ``simulator``, ``task``, ``env_name``, ``config`` (the
  simulator config, the policy and its config, seed, n_envs) and ``replay``: per demo the
  episode seed, env index, reset seed, batch size and the drawn episode parameters.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError, SimulationError
from .workers import map_jobs, process_pool

#: the per-step columns of a demo's ``states`` dataset
STATE_COLUMNS: tuple[tuple[str, int], ...] = (
    ("episode_seed", 1),
    ("env_index", 1),
    ("step", 1),
    ("joint_pos", 7),
    ("joint_vel", 7),
    ("finger_pos", 2),
    ("object_pos", 3),
    ("object_quat", 4),
    ("object_linvel", 3),
    ("object_angvel", 3),
    ("executed_action", 8),
)
STATE_DIM = sum(w for _, w in STATE_COLUMNS)
#: control steps recorded past an episode's first success: the arm comes to rest (joint speed
#: under 0.05 rad/s) 8-19 steps after it (median 12, 32 fsm-demo lift demos); long enough for
#: rest at the goal, short enough not to teach standing still (25 steps did: the learned
#: policy then stalled before the grasp; docs/results/policy_recipe.md)
DEFAULT_HOLD_STEPS = 14
#: what a `WorkerProcessDied` from demo collection tells the user to do
_POOL_FIX = (
    "collect with fewer workers (--workers) or fewer envs per worker (--n-envs), or with "
    "--workers 1 to run in this process."
)
_EPISODE_KEYS = ("object_start_m", "goal_m", "start_fixture_m", "goal_fixture_m", "slot_m")


def state_slice(name: str) -> slice:
    """Where column block `name` of `STATE_COLUMNS` sits in a demo's ``states``."""
    start = 0
    for key, width in STATE_COLUMNS:
        if key == name:
            return slice(start, start + width)
        start += width
    raise KeyError(name)


def episode_seed(seed: int, episode: int) -> int:
    """The seed of episode `episode` of a collection seeded with `seed` (uint32)."""
    return int(np.random.SeedSequence(seed, spawn_key=(episode,)).generate_state(1)[0])


def chunk_seed(seed: int, chunk: int) -> int:
    """The reset seed of chunk `chunk` for simulators without per-env seeds (uint32)."""
    return int(np.random.SeedSequence(seed, spawn_key=(1 << 30, chunk)).generate_state(1)[0])


@dataclass
class RecordedEpisode:
    """One finished episode of a chunk (arrays `(T, ...)`)."""

    episode: int
    success: bool
    violation: str | None
    obs: np.ndarray
    next_obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    states: np.ndarray
    replay: dict[str, Any] = field(default_factory=dict)
    phases: list[str] = field(default_factory=list)

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])


@dataclass
class DemoReport:
    """What `collect_demos` did.

    Attributes:
        path: the file written (None when nothing was written).
        n_demos: successful episodes written. n_attempts: episodes run.
        n_violations: attempts that ended in a safety violation.
        mean_length: mean control steps of the written demos.
        seconds: wall time (s).
    """

    path: Path | None
    n_demos: int
    n_attempts: int
    n_violations: int
    mean_length: float
    seconds: float

    @property
    def success_rate(self) -> float:
        return self.n_demos / max(self.n_attempts, 1)


def _state_rows(
    state: Any, seeds: np.ndarray, index: np.ndarray, executed: np.ndarray
) -> np.ndarray:
    n = state.n_envs
    cols = [
        seeds.reshape(n, 1).astype(np.float64),
        index.reshape(n, 1).astype(np.float64),
        np.asarray(state.step, dtype=np.float64).reshape(n, 1),
        state.joint_pos, state.joint_vel, state.finger_pos, state.object_pos, state.object_quat,
        state.object_linvel, state.object_angvel, executed,
    ]  # fmt: skip
    return np.concatenate([np.asarray(c, dtype=np.float64).reshape(n, -1) for c in cols], axis=1)


_CACHE: dict[str, Any] = {}


def _cached(key: str, build: Any) -> Any:
    if key not in _CACHE:
        _CACHE[key] = build()
    return _CACHE[key]


def close_cached() -> None:
    """Close the envs this process built for collection (workers exit instead)."""
    for value in _CACHE.values():
        close = getattr(value, "close", None)
        if callable(close) and hasattr(value, "task_state"):
            close()
    _CACHE.clear()


@dataclass
class _ChunkRun:
    """What a chunk's episodes recorded step by step, and how each ended."""

    n: int
    rec: dict[str, list[np.ndarray]] = field(
        default_factory=lambda: {k: [] for k in ("obs", "next", "act", "rew", "st")}
    )
    phases: list[list[str]] = field(default_factory=list)
    end_step: np.ndarray = field(init=False)
    success: np.ndarray = field(init=False)
    violation: list[str | None] = field(init=False)

    def __post_init__(self) -> None:
        self.end_step = np.full(self.n, -1)
        self.success = np.zeros(self.n, dtype=bool)
        self.violation = [None] * self.n


def run_chunk(job: Mapping[str, Any]) -> list[RecordedEpisode]:
    """Run one chunk of episodes to completion (a top-level function: spawn-safe).

    Args:
        job: ``simulator``, ``task``, ``n_envs``, ``sim_config`` (dict), ``policy`` (registry
            name), ``policy_config`` (dict), ``seed``, ``chunk``, ``max_steps`` (or None).
    """
    env, policy = _chunk_components(job)
    n = int(job["n_envs"])
    seed, chunk = int(job["seed"]), int(job["chunk"])
    episodes = np.arange(chunk * n, chunk * n + n)
    seeds = np.array([episode_seed(seed, int(e)) for e in episodes], dtype=np.int64)
    per_env = bool(getattr(env, "seeds_per_env", False))
    reset_seed: Any = seeds if per_env else chunk_seed(seed, chunk)
    obs, _ = env.reset(seed=reset_seed)
    policy.reset(n_envs=n)
    if hasattr(policy, "seed_episodes"):
        policy.seed_episodes(seeds)
    first = env.task_state()
    layout = {k: np.asarray(first.layout[k]) for k in _EPISODE_KEYS if k in first.layout}
    run = _ChunkRun(n)
    _run_to_the_end(env, policy, obs, first, seeds, job, run)
    replay_of = _replay_info(episodes, seeds, per_env, reset_seed, layout)
    stacked = {k: np.stack(v, axis=1) for k, v in run.rec.items()}  # (n, T, ...)
    out_eps = []
    for i in range(n):
        t_end = int(run.end_step[i]) + 1
        dones = np.zeros(t_end, dtype=np.int64)
        dones[-1] = 1
        out_eps.append(
            RecordedEpisode(
                episode=int(episodes[i]),
                success=bool(run.success[i]),
                violation=run.violation[i],
                obs=stacked["obs"][i, :t_end],
                next_obs=stacked["next"][i, :t_end],
                actions=stacked["act"][i, :t_end],
                rewards=stacked["rew"][i, :t_end],
                dones=dones,
                states=stacked["st"][i, :t_end],
                replay=replay_of(i),
                phases=[p[i] for p in run.phases[:t_end]],
            )
        )
    return out_eps


def _chunk_components(job: Mapping[str, Any]) -> tuple[Any, Any]:
    """The chunk's env and policy (cached per worker process)."""
    from . import create, make_env

    sim, task, n = job["simulator"], job["task"], int(job["n_envs"])
    sim_cfg = dict(job.get("sim_config") or {})
    env = _cached(
        json.dumps(["env", sim, task, n, sim_cfg], sort_keys=True),
        lambda: make_env(sim, task, n_envs=n, **sim_cfg),
    )
    pcfg = dict(job.get("policy_config") or {})
    policy = _cached(
        json.dumps(["policy", job["policy"], pcfg], sort_keys=True),
        lambda: create("backup", job["policy"], **pcfg),
    )
    return env, policy


def _run_to_the_end(
    env: Any,
    policy: Any,
    obs: np.ndarray,
    first: Any,
    seeds: np.ndarray,
    job: Mapping[str, Any],
    run: _ChunkRun,
) -> None:
    """Step every env until each episode ended (success past the hold, violation, timeout)."""
    n = run.n
    hold = int(job.get("hold_steps") or 0)
    cap = int(job.get("max_steps") or 10_000)
    index = np.arange(n)
    alive = np.ones(n, dtype=bool)
    first_success = np.full(n, -1)
    for t in range(cap):
        state = first if t == 0 else env.task_state()
        out = policy.act(state, obs, alive)
        action = np.asarray(out.action, dtype=np.float64)
        # a DART-style demonstrator executes a perturbed action and names the clean one its
        # label (FsmDemonstrator.label_action); other policies record what they executed
        label = np.asarray(getattr(policy, "label_action", action), dtype=np.float64)
        nxt, reward, term, trunc, info = env.step(action)
        run.rec["obs"].append(np.asarray(obs, dtype=np.float64))
        run.rec["next"].append(np.asarray(nxt, dtype=np.float64))
        run.rec["act"].append(label.copy())
        run.rec["rew"].append(np.asarray(reward, dtype=np.float64))
        run.rec["st"].append(_state_rows(state, seeds, index, action))
        run.phases.append(list(out.phase))
        succ = np.asarray(info["success"], dtype=bool)
        viol = np.asarray(info["safety_violation"], dtype=bool)
        first_success = np.where((first_success < 0) & succ & alive, t, first_success)
        waiting = (first_success >= 0) & (t - first_success < hold) & ~viol
        succ = succ & ~waiting
        term = np.asarray(term, bool) & ~waiting
        finished = alive & (succ | viol | term | np.asarray(trunc, bool))
        for i in np.flatnonzero(finished).tolist():
            run.end_step[i] = t
            run.success[i] = bool(succ[i]) and not bool(viol[i])
            if viol[i]:
                run.violation[i] = str(info.get("violation_kind", [None] * n)[i] or "violation")
        alive &= ~finished
        obs = nxt
        if not alive.any():
            return
    raise SimulationError(
        f"chunk {int(job['chunk'])}: {int(alive.sum())} episodes neither succeeded nor "
        f"truncated within {cap} steps. Fix: set the simulator's max_episode_steps."
    )


def _replay_info(
    episodes: np.ndarray,
    seeds: np.ndarray,
    per_env: bool,
    reset_seed: Any,
    layout: dict[str, np.ndarray],
) -> Callable[[int], dict[str, Any]]:
    """Env i -> what `replay_demo` needs to replay its episode."""
    n = len(episodes)

    def info(i: int) -> dict[str, Any]:
        return {
            "episode": int(episodes[i]),
            "episode_seed": int(seeds[i]),
            "env_index": int(i) if not per_env else 0,
            "slot": int(i),
            "reset_seed": int(seeds[i]) if per_env else int(reset_seed),
            "n_envs": 1 if per_env else n,
            "seed_mode": "per_env" if per_env else "batch",
            "episode_params": {k: v[i].tolist() for k, v in layout.items()},
        }

    return info


def collect_episodes(
    simulator: str,
    task: str,
    n: int,
    *,
    seed: int = 0,
    n_envs: int = 8,
    workers: int = 1,
    policy: str = "fsm-demo",
    policy_config: Mapping[str, Any] | None = None,
    sim_config: Mapping[str, Any] | None = None,
    max_attempts: int | None = None,
    keep_failures: bool = False,
    hold_steps: int = DEFAULT_HOLD_STEPS,
    progress: bool = False,
) -> tuple[list[RecordedEpisode], dict[str, int]]:
    """Run chunks until `n` episodes succeeded; return them (attempt order) and counts.

    The counts are ``attempts`` (episodes run up to the n-th success) and ``violations``
    (those that ended in a safety violation).

    Args:
        keep_failures: return every attempted episode up to the n-th success instead.
        max_attempts: give up after this many episodes (default ``4 * n + 2 * n_envs``).
        hold_steps: record this many control steps past each episode's first success (the
            module docstring); 0 stops at the first success.
    """
    if hold_steps < 0:
        raise ConfigError(f"hold_steps={hold_steps} must be >= 0. Fix: pass 0 or more steps.")
    if n < 1:
        raise ConfigError(f"n={n}: ask for at least one demonstration. Fix: --demos 1 or more.")
    if n_envs < 1 or workers < 1:
        raise ConfigError(f"n_envs={n_envs}, workers={workers}: both must be >= 1.")
    limit = max_attempts if max_attempts is not None else 4 * n + 2 * n_envs
    n_chunks_max = max(1, math.ceil(limit / n_envs))
    base = {
        "simulator": simulator, "task": task, "n_envs": n_envs, "seed": seed,
        "sim_config": dict(sim_config or {}), "policy": policy,
        "policy_config": dict(policy_config or {}), "hold_steps": int(hold_steps),
    }  # fmt: skip
    kept: list[RecordedEpisode] = []
    n_success = 0
    attempts = 0
    violations = 0
    with contextlib.ExitStack() as stack:
        bar = stack.enter_context(contextlib.closing(_progress(n, f"{simulator}/{task}", progress)))
        pool = stack.enter_context(process_pool(workers)) if workers > 1 else None
        chunk = 0
        while n_success < n and chunk < n_chunks_max:
            wave = list(range(chunk, min(chunk + workers, n_chunks_max)))
            chunk += len(wave)
            jobs = [{**base, "chunk": c} for c in wave]
            results = map_jobs(pool, run_chunk, jobs, what="demo-collection", fix=_POOL_FIX)
            for eps in results:
                for ep in eps:
                    if n_success >= n:
                        break
                    attempts += 1
                    violations += ep.violation is not None
                    if ep.success:
                        n_success += 1
                        bar.update(1)
                    if ep.success or keep_failures:
                        kept.append(ep)
    return kept, {"attempts": attempts, "violations": violations}


class _NoBar:
    def update(self, k: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, desc: str, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="demo")


def collect_demos(
    simulator: str,
    task: str,
    n: int,
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    n_envs: int = 8,
    workers: int = 1,
    policy: str = "fsm-demo",
    policy_config: Mapping[str, Any] | None = None,
    sim_config: Mapping[str, Any] | None = None,
    valid_fraction: float = 0.1,
    max_attempts: int | None = None,
    hold_steps: int = DEFAULT_HOLD_STEPS,
    progress: bool = False,
) -> DemoReport:
    """Collect `n` successful demonstrations and write them atomically in robomimic's layout.

    Raises:
        SimulationError: fewer than `n` episodes succeeded within the attempt budget.
    """
    from .datasets import write_robomimic

    start = time.perf_counter()
    eps, counts = collect_episodes(
        simulator, task, n, seed=seed, n_envs=n_envs, workers=workers, policy=policy,
        policy_config=policy_config, sim_config=sim_config, max_attempts=max_attempts,
        hold_steps=hold_steps, progress=progress,
    )  # fmt: skip
    attempts = counts["attempts"]
    if len(eps) < n:
        raise SimulationError(
            f"only {len(eps)} of {attempts} {policy!r} episodes of {simulator}/{task} succeeded; "
            f"{n} were asked for. Fix: raise max_attempts or check the policy on this task."
        )
    names = [f"demo_{k}" for k in range(len(eps))]
    n_valid = min(len(eps) - 1, max(1, round(valid_fraction * len(eps)))) if len(eps) > 1 else 0
    env_args = {
        "simulator": simulator,
        "task": task,
        "env_name": task,
        "type": simulator,
        "config": {
            "sim_config": dict(sim_config or {}),
            "policy": policy,
            "policy_config": dict(policy_config or {}),
            "seed": seed,
            "n_envs": n_envs,
            "hold_steps": hold_steps,
            "state_columns": [list(c) for c in STATE_COLUMNS],
        },
        "replay": {name: ep.replay for name, ep in zip(names, eps)},
    }
    records = [
        {"name": name, "obs": ep.obs, "next_obs": ep.next_obs, "actions": ep.actions,
         "rewards": ep.rewards, "dones": ep.dones, "states": ep.states}
        for name, ep in zip(names, eps)
    ]  # fmt: skip
    masks = {"train": names[: len(names) - n_valid], "valid": names[len(names) - n_valid :]}
    path = write_robomimic(out, records, env_args, masks=masks)
    return DemoReport(
        path=Path(path),
        n_demos=len(eps),
        n_attempts=attempts,
        n_violations=counts["violations"],
        mean_length=float(np.mean([ep.length for ep in eps])),
        seconds=time.perf_counter() - start,
    )


def replay_demo(path: str | os.PathLike[str], demo: str) -> tuple[np.ndarray, np.ndarray]:
    """Replay a demo's actions in a fresh simulator; return `(obs, recorded_obs)` `(T, 29)`.

    Builds the simulator named in ``env_args``, resets it exactly as the collection did and
    steps the recorded actions; for a deterministic simulator the two arrays are equal.
    """
    from . import make_env
    from .datasets import read_robomimic

    ds = read_robomimic(path, demos=[demo], with_hash=False)
    args = ds.env_args
    info = args["replay"][demo]
    ep = ds.episodes[0]
    env = make_env(args["simulator"], args["task"], n_envs=int(info["n_envs"]),
                   **dict(args["config"].get("sim_config") or {}))  # fmt: skip
    try:
        seed: Any = info["reset_seed"]
        if info["seed_mode"] == "per_env":
            seed = np.array([int(seed)], dtype=np.int64)
        obs, _ = env.reset(seed=seed)
        row = int(info["env_index"])
        cols = state_slice("executed_action")
        executed = (
            ep.states[:, cols]
            if ep.states is not None and ep.states.shape[1] >= cols.stop
            else ep.actions  # a file written before the executed column existed
        )
        got = []
        for a in executed:
            got.append(obs[row].copy())
            batch = np.repeat(a[None], env.n_envs, axis=0)
            obs, *_ = env.step(batch)
        return np.asarray(got), ep.obs
    finally:
        env.close()
