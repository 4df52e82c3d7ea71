"""Rollouts: the ensemble acting alone, recorded for calibration (robomimic HDF5 + extras).

The file is robomimic-compatible (`safechem_core.datasets.write_robomimic`) plus, per demo,
``sigma2`` `(T, A)`, ``member_actions`` `(T, M, 8)` and attrs ``success``, ``violation_kind``
("" for none), ``length``, ``seed``; ``data`` attrs hold ``simulator``, ``task``, ``size`` and
``checkpoint_hash`` (the estimator's, which the thresholds are bound to).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..errors import DatasetError, SafechemError
from .components import estimator_config, make_env, make_estimator
from .config import PipelineConfig, config_hash
from .executors import run_tasks
from .runner import EnsemblePolicy, EpisodeResult, run_episodes


@dataclass(frozen=True)
class RolloutSet:
    """Rollouts read back for calibration.

    Attributes:
        sigma2: per episode a `(T_e, A)` array; success `(E,)` bool; violation_kind per episode
        (None if none); length `(E,)` int; seed `(E,)` int; attrs: the file's data attrs.
    """

    path: Path
    sigma2: list[np.ndarray]
    success: np.ndarray
    violation_kind: list[str | None]
    length: np.ndarray
    seed: np.ndarray
    attrs: dict[str, Any]

    @property
    def checkpoint_hash(self) -> str | None:
        value = self.attrs.get("checkpoint_hash") or None
        return str(value) if value else None

    def padded(self, components: list[int]) -> np.ndarray:
        """`(E, T_max, len(components))` sigma2, zero-padded past each episode's end."""
        t_max = int(self.length.max()) if len(self.length) else 0
        out = np.zeros((len(self.sigma2), t_max, len(components)))
        for e, s in enumerate(self.sigma2):
            out[e, : s.shape[0]] = s[:, components]
        return out


def rollout_shard(
    cfg_data: dict[str, Any], simulator: str, task: str, size: int, seeds: list[int]
) -> tuple[str | None, list[EpisodeResult]]:
    """One shard of rollouts (a picklable executor task): `(checkpoint_hash, episodes)`."""
    cfg = PipelineConfig.model_validate(cfg_data)
    env = make_env(cfg, simulator, task, min(cfg.rollouts.n_envs, len(seeds)))
    try:
        est = make_estimator(cfg, simulator, task, size)
        episodes = run_episodes(env, EnsemblePolicy(est), seeds, record=True)
        return getattr(est, "checkpoint_hash", None), episodes
    finally:
        env.close()


def collect_rollouts(
    cfg: PipelineConfig,
    simulator: str,
    task: str,
    size: int,
    out: str | os.PathLike[str],
    progress: Any = None,
) -> Path:
    """Run `cfg.rollouts.n_episodes` episodes of the size-`size` ensemble alone; write `out`.

    Episode i uses seed ``cfg.rollouts.seed + i``. Shards run on `cfg.executor`.
    """
    r = cfg.rollouts
    seeds = [r.seed + i for i in range(r.n_episodes)]
    n_shards = min(r.shards, len(seeds))
    bounds = np.linspace(0, len(seeds), n_shards + 1).astype(int)
    data = cfg.model_dump(mode="json")
    tasks = [
        (
            f"{simulator}/{task}/m{size}/shard{i}",
            rollout_shard,
            (data, simulator, task, size, seeds[bounds[i] : bounds[i + 1]]),
        )
        for i in range(n_shards)
    ]
    outcomes = run_tasks(tasks, cfg.executor, on_done=progress)
    failed = [o for o in outcomes if not o.ok]
    if failed:
        raise SafechemError(
            f"rollouts {simulator}/{task}/m{size}: {len(failed)} shard(s) failed: "
            f"{failed[0].key}: {failed[0].error}. Nothing was written; rerun the command."
        )
    episodes = [ep for o in outcomes for ep in o.result[1]]
    est_hash = outcomes[0].result[0]
    tag = rollouts_hash(cfg, simulator, task, size)
    return write_rollouts(out, episodes, cfg, simulator, task, size, est_hash, tag)


def rollouts_hash(cfg: PipelineConfig, simulator: str, task: str, size: int) -> str:
    """The hash of every setting that determines a rollouts file."""
    r = cfg.rollouts
    return config_hash(
        {
            "seeds": [r.seed, r.n_episodes],
            "simulator": simulator,
            "task": task,
            "size": size,
            "estimator": [cfg.estimator.name, estimator_config(cfg, simulator, task, size)],
            "sim": cfg.simulator_config.get(simulator, {}),
            "max_steps": cfg.max_episode_steps,
        }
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
    checkpoint_hash: str | None,
    tag: str = "",
) -> Path:
    """Write recorded episodes atomically (robomimic layout + the extra datasets).

    `tag` (stored as ``data.attrs['pipeline_hash']``) identifies the settings that made them.
    """
    import h5py

    from ..datasets import write_robomimic

    target = Path(path)
    demos = []
    for i, ep in enumerate(episodes):
        if ep.obs is None or ep.actions is None:
            raise DatasetError(f"{target}: episode seed={ep.seed} was not recorded")
        dones = np.zeros(ep.length, dtype=np.int64)
        dones[-1] = 1
        demos.append(
            {
                "name": f"demo_{i}",
                "obs": ep.obs,
                "actions": ep.actions,
                "rewards": ep.rewards,
                "dones": dones,
            }
        )
    env_args = {
        "type": "safechem",
        "simulator": simulator,
        "task": task,
        "env_kwargs": {
            "max_episode_steps": cfg.max_episode_steps,
            **cfg.simulator_config.get(simulator, {}),
        },
        "estimator": {
            "name": cfg.estimator.name,
            "config": estimator_config(cfg, simulator, task, size),
        },
    }
    with atomic_path(target) as tmp:
        write_robomimic(tmp, demos, env_args)
        with h5py.File(tmp, "a") as fh:
            data = fh["data"]
            data.attrs["simulator"] = simulator
            data.attrs["task"] = task
            data.attrs["size"] = int(size)
            data.attrs["checkpoint_hash"] = checkpoint_hash or ""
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


def load_rollouts(path: str | os.PathLike[str]) -> RolloutSet:
    """Read a rollouts file's per-episode variance and outcomes."""
    import h5py

    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: rollouts file not found. Fix: run `safechem-shield rollouts`.")
    with h5py.File(p, "r") as fh:
        data = fh["data"]
        names = sorted(
            (k for k in data.keys() if k.startswith("demo_")), key=lambda k: int(k.split("_")[1])
        )
        sig, succ, kinds, lens, seeds = [], [], [], [], []
        for name in names:
            grp = data[name]
            if "sigma2" not in grp:
                raise DatasetError(
                    f"{p}: {name} has no 'sigma2' dataset; this is a plain demo file, not "
                    "rollouts. Fix: run `safechem-shield rollouts` to record them."
                )
            sig.append(np.asarray(grp["sigma2"][()], dtype=np.float64))
            succ.append(bool(grp.attrs["success"]))
            kinds.append(str(grp.attrs["violation_kind"]) or None)
            lens.append(int(grp.attrs["length"]))
            seeds.append(int(grp.attrs["seed"]))
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in data.attrs.items()}
    return RolloutSet(
        p,
        sig,
        np.array(succ, dtype=bool),
        kinds,
        np.array(lens, dtype=np.int64),
        np.array(seeds, dtype=np.int64),
        attrs,
    )
