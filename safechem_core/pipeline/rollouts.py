"""Rollouts: the ensemble acting alone, recorded for calibration (robomimic HDF5 + extras).

The file is robomimic-compatible (`safechem_core.datasets.write_robomimic`: robomimic-valid
``env_args``, per-step ``states`` `(T, 40)` with the columns of
`safechem_core.demos.STATE_COLUMNS`, filter keys ``mask/success``, ``mask/failed`` and
``mask/violation`` (the failed episodes that ended in a safety violation)) plus, per demo,
``sigma2`` `(T, A)`, ``member_actions`` `(T, M, 8)` and attrs ``success``, ``violation_kind``
("" for none), ``length``, ``seed``; ``data`` attrs hold ``simulator``, ``task``, ``size`` and
``pipeline_hash``; the root attrs ``estimator_key`` and ``estimator_identity`` bind the file
to the estimator (written and read by `safechem_core.calibration.rollouts`, the one reader and
writer of that part, as spec/CALIBRATION.md §3 says).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..calibration.rollouts import read_rollouts_hdf5, write_rollouts_identity
from ..errors import ConfigError, DatasetError, SafechemError
from ..interfaces import CheckpointHashAlias, estimator_key_of
from ..schemas import EstimatorIdentity
from .components import ComponentSpec, env_spec
from .config import PipelineConfig
from .executors import run_tasks
from .plan import SizePlan, size_plan
from .plan import rollouts_hash as rollouts_hash  # re-exported: it was defined here
from .runner import EnsemblePolicy, EpisodeResult, run_episodes

#: rollouts are held in memory until written (obs, actions, sigma2, member actions per step:
#: ~1 kB a step at 15 members, so 10^4 episodes of 500 steps are ~5 GB); more is refused
MAX_ROLLOUT_EPISODES = 10_000
#: episodes of one evaluation cell (groups x episodes per group); results are per episode
MAX_CELL_EPISODES = 100_000


def check_counts(cfg: PipelineConfig) -> None:
    """Refuse episode counts that would exhaust memory, before any work (the bound named)."""
    r, ev = cfg.rollouts, cfg.evaluation
    if r.n_episodes > MAX_ROLLOUT_EPISODES:
        raise ConfigError(
            f"rollouts.n_episodes = {r.n_episodes} exceeds the bound {MAX_ROLLOUT_EPISODES} "
            "(every recorded episode is held in memory until the file is written). Fix: "
            f"record at most {MAX_ROLLOUT_EPISODES} (e.g. --rollout-episodes 500)."
        )
    per_cell = ev.n_groups * ev.episodes_per_group
    if per_cell > MAX_CELL_EPISODES:
        raise ConfigError(
            f"evaluation.n_groups x episodes_per_group = {ev.n_groups} x "
            f"{ev.episodes_per_group} = {per_cell} exceeds the bound {MAX_CELL_EPISODES} "
            f"episodes per cell. Fix: lower --groups or --episodes (at most "
            f"{MAX_CELL_EPISODES} together)."
        )


@dataclass(frozen=True)
class RolloutSet:
    """Rollouts read back for calibration.

    Attributes:
        sigma2: per episode a `(T_e, A)` array; success `(E,)` bool; violation_kind per episode
        (None if none); length `(E,)` int; seed `(E,)` int; attrs: the file's data attrs;
        estimator_key / estimator: what the file is bound to (root attrs; ``checkpoint_hash``
        is the deprecated alias of `estimator_key`).
    """

    path: Path
    sigma2: list[np.ndarray]
    success: np.ndarray
    violation_kind: list[str | None]
    length: np.ndarray
    seed: np.ndarray
    attrs: dict[str, Any]
    estimator_key: str | None = None
    estimator: EstimatorIdentity | None = None
    checkpoint_hash = CheckpointHashAlias()

    def padded(self, components: list[int]) -> np.ndarray:
        """`(E, T_max, len(components))` sigma2, zero-padded past each episode's end."""
        t_max = int(self.length.max()) if len(self.length) else 0
        out = np.zeros((len(self.sigma2), t_max, len(components)))
        for e, s in enumerate(self.sigma2):
            out[e, : s.shape[0]] = s[:, components]
        return out


def rollout_shard(
    cfg_data: dict[str, Any], simulator: str, task: str, size: int, seeds: list[int]
) -> tuple[tuple[str | None, dict[str, Any] | None], list[EpisodeResult]]:
    """One shard of rollouts from a config (`shard_episodes` with its specs resolved here):
    `((estimator_key, identity as a dict or None), episodes)`."""
    cfg = PipelineConfig.model_validate(cfg_data)
    est = size_plan(cfg, simulator, task, size).estimator
    n_envs = min(cfg.rollouts.n_envs, len(seeds))
    return shard_episodes(env_spec(cfg, simulator, task), est, n_envs, seeds)


def shard_episodes(
    env: ComponentSpec, estimator: ComponentSpec, n_envs: int, seeds: list[int]
) -> tuple[tuple[str | None, dict[str, Any] | None], list[EpisodeResult]]:
    """One shard of rollouts (a picklable executor task; the specs are the plan's):
    `((estimator_key, identity as a dict or None), episodes)`."""
    sim = env.build(n_envs=n_envs)
    try:
        est = estimator.build()
        episodes = run_episodes(sim, EnsemblePolicy(est), seeds, record=True)
        return _identity_of(est), episodes
    finally:
        sim.close()


def _identity_of(est: Any) -> tuple[str | None, dict[str, Any] | None]:
    # `identity` is the ensemble's structured record; other estimators name only a key
    ident = getattr(est, "identity", None)
    key = estimator_key_of(est)
    if isinstance(ident, EstimatorIdentity):
        return ident.key(), ident.model_dump(mode="json")
    return (str(key) if key else None), None


def collect_rollouts(
    cfg: PipelineConfig,
    simulator: str,
    task: str,
    size: int,
    out: str | os.PathLike[str],
    progress: Any = None,
    *,
    plan: SizePlan | None = None,
    env: ComponentSpec | None = None,
) -> Path:
    """Run `cfg.rollouts.n_episodes` episodes of the size-`size` ensemble alone; write `out`.

    Episode i uses seed ``cfg.rollouts.seed + i``. Shards run on `cfg.executor`. `plan` /
    `env`: this size's entry and its simulator from the run's plan (resolved here without).
    """
    check_counts(cfg)
    sp = plan if plan is not None else size_plan(cfg, simulator, task, size)
    sim = env if env is not None else env_spec(cfg, simulator, task)
    r = cfg.rollouts
    seeds = [r.seed + i for i in range(r.n_episodes)]
    n_shards = min(r.shards, len(seeds))
    bounds = np.linspace(0, len(seeds), n_shards + 1).astype(int)
    tasks = []
    for i in range(n_shards):
        shard = seeds[bounds[i] : bounds[i + 1]]
        args = (sim, sp.estimator, min(r.n_envs, len(shard)), shard)
        tasks.append((f"{simulator}/{task}/m{size}/shard{i}", shard_episodes, args))
    outcomes = run_tasks(tasks, cfg.executor, on_done=progress)
    failed = [o for o in outcomes if not o.ok]
    if failed:
        raise SafechemError(
            f"rollouts {simulator}/{task}/m{size}: {len(failed)} shard(s) failed: "
            f"{failed[0].key}: {failed[0].error}. Nothing was written; rerun the command."
        )
    episodes = [ep for o in outcomes for ep in o.result[1]]
    est_hash, ident = outcomes[0].result[0]
    tag = sp.rollouts_hash or rollouts_hash(cfg, simulator, task, size, sp.estimator)
    identity = EstimatorIdentity.model_validate(ident) if ident is not None else None
    return write_rollouts(
        out, episodes, cfg, simulator, task, size, est_hash, tag, identity, plan=sp
    )


def rollouts_current(path: Path, tag: str) -> bool:
    """Whether `path` holds rollouts made with the settings hashed in `tag`."""
    import h5py

    if not path.exists():
        return False
    try:
        with h5py.File(path, "r") as fh:
            return str(fh["data"].attrs.get("pipeline_hash", "")) == tag
    except (OSError, KeyError):
        return False


def write_rollouts(
    path: str | os.PathLike[str],
    episodes: list[EpisodeResult],
    cfg: PipelineConfig,
    simulator: str,
    task: str,
    size: int,
    estimator_key: str | None,
    tag: str = "",
    estimator: EstimatorIdentity | None = None,
    *,
    plan: SizePlan | None = None,
) -> Path:
    """Write recorded episodes atomically (robomimic layout + the extra datasets).

    `tag` (stored as ``data.attrs['pipeline_hash']``) identifies the settings that made them;
    `estimator_key` / `estimator` go to the root attributes (spec/CALIBRATION.md §3).
    `plan`: this size's entry of the run's plan (resolved here without).
    """
    sp = plan if plan is not None else size_plan(cfg, simulator, task, size)
    import h5py

    from ..datasets import write_robomimic
    from ..datasets.states import state_columns

    target = Path(path)
    demos = [_demo_record(target, i, ep) for i, ep in enumerate(episodes)]
    env_args = {
        "simulator": simulator,
        "task": task,
        "env_kwargs": {
            "max_episode_steps": cfg.max_episode_steps,
            **cfg.simulator_config.get(simulator, {}),
        },
        "config": {"state_columns": state_columns()},
        "estimator": sp.estimator.as_dict(),
    }
    with atomic_path(target) as tmp:
        write_robomimic(tmp, demos, env_args, masks=outcome_masks(episodes))
        with h5py.File(tmp, "a") as fh:
            write_rollouts_identity(fh, estimator_key, estimator)
            data = fh["data"]
            data.attrs["simulator"] = simulator
            data.attrs["task"] = task
            data.attrs["size"] = int(size)
            data.attrs["pipeline_hash"] = tag
            for i, ep in enumerate(episodes):
                grp = data[f"demo_{i}"]
                sigma2 = ep.sigma2 if ep.sigma2 is not None else np.zeros((ep.length, 0))
                grp.create_dataset("sigma2", data=np.asarray(sigma2, dtype=np.float64))
                members = (
                    ep.member_actions
                    if ep.member_actions is not None
                    else np.zeros((ep.length, 0, 8))
                )
                grp.create_dataset("member_actions", data=np.asarray(members, np.float64))
                grp.attrs["success"] = bool(ep.success)
                grp.attrs["violation_kind"] = ep.violation_kind or ""
                grp.attrs["length"] = int(ep.length)
                grp.attrs["seed"] = int(ep.seed)
    return target


def _demo_record(target: Path, i: int, ep: EpisodeResult) -> dict[str, Any]:
    if ep.obs is None or ep.actions is None:
        raise DatasetError(f"{target}: episode seed={ep.seed} was not recorded")
    dones = np.zeros(ep.length, dtype=np.int64)
    dones[-1] = 1
    return {
        "name": f"demo_{i}",
        "obs": ep.obs,
        "actions": ep.actions,
        "rewards": ep.rewards,
        "dones": dones,
        "states": ep.states,
    }


def outcome_masks(episodes: list[EpisodeResult]) -> dict[str, list[str]]:
    """robomimic filter keys by outcome: ``success``, ``failed`` (every other episode) and
    ``violation`` (the failed ones that ended in a safety violation); demo names as written."""
    names = [f"demo_{i}" for i in range(len(episodes))]
    return {
        "success": [n for n, ep in zip(names, episodes) if ep.success],
        "failed": [n for n, ep in zip(names, episodes) if not ep.success],
        "violation": [n for n, ep in zip(names, episodes) if ep.violation_kind],
    }


def load_rollouts(path: str | os.PathLike[str]) -> RolloutSet:
    """Read a rollouts file's per-episode variance and outcomes (the calibration reader's
    HDF5 part plus the pipeline's per-episode attrs)."""
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: rollouts file not found. Fix: run `safechem-shield rollouts`.")
    ro = read_rollouts_hdf5(p)
    sig, succ, kinds, lens, seeds = [], [], [], [], []
    for ep in ro.episodes:
        if not ep.name.startswith("demo_"):
            continue
        missing = [k for k in ("violation_kind", "length", "seed") if k not in ep.attrs]
        if missing:
            raise DatasetError(
                f"{p}: data/{ep.name} lacks the attributes {missing}; this is not a pipeline "
                "rollouts file. Fix: record it with `safechem-shield rollouts` (or calibrate "
                "it without --grid)."
            )
        sig.append(ep.sigma2)
        succ.append(ep.success)
        kinds.append(str(ep.attrs["violation_kind"]) or None)
        lens.append(int(ep.attrs["length"]))
        seeds.append(int(ep.attrs["seed"]))
    return RolloutSet(
        p,
        sig,
        np.array(succ, dtype=bool),
        kinds,
        np.array(lens, dtype=np.int64),
        np.array(seeds, dtype=np.int64),
        ro.data_attrs,
        ro.estimator_key,
        ro.estimator,
    )
