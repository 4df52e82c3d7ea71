"""Building a cell's components (simulator, estimator of size k, backup) from a `PipelineConfig`."""

from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from ..interfaces import BackupController, Switcher, TaskEnv, UncertaintyEstimator
from ..plugins import get_host
from .config import PipelineConfig


def size_field(cfg: PipelineConfig) -> str:
    """The estimator config field that sets the ensemble size (first k members)."""
    if cfg.size_field is not None:
        return cfg.size_field
    fields = get_host().config_model("estimator", cfg.estimator.name).model_fields
    for name in ("members", "n_members"):
        if name in fields:
            return name
    raise ConfigError(
        f"estimator {cfg.estimator.name!r} has no 'members' or 'n_members' config field, so "
        "the sweep cannot choose its ensemble size. Fix: set size_field in the pipeline config."
    )


def make_env(cfg: PipelineConfig, simulator: str, task: str, n_envs: int) -> TaskEnv:
    """The simulator for `task` with `n_envs` envs (config: `simulator_config[simulator]`)."""
    extra: dict[str, Any] = dict(cfg.simulator_config.get(simulator, {}))
    if cfg.max_episode_steps is not None:
        extra.setdefault("max_episode_steps", cfg.max_episode_steps)
    env: TaskEnv = get_host().create("simulator", simulator, task=task, n_envs=n_envs, **extra)
    return env


def estimator_config(cfg: PipelineConfig, simulator: str, task: str, size: int) -> dict[str, Any]:
    """The resolved estimator config of a size-`size` ensemble for `task`."""
    conf = cfg.estimator.resolved(task, simulator)
    conf[size_field(cfg)] = size
    return conf


def make_estimator(
    cfg: PipelineConfig, simulator: str, task: str, size: int
) -> UncertaintyEstimator:
    """The first `size` members of the configured ensemble."""
    est: UncertaintyEstimator = get_host().create(
        "estimator", cfg.estimator.name, **estimator_config(cfg, simulator, task, size)
    )
    return est


def make_backup(cfg: PipelineConfig, simulator: str, task: str) -> BackupController:
    """The backup controller of `simulator`."""
    ref = cfg.backup_for(simulator)
    conf = ref.resolved(task, simulator)
    model = get_host().config_model("backup", ref.name)
    if "task" in model.model_fields:
        conf.setdefault("task", task)
    backup: BackupController = get_host().create("backup", ref.name, **conf)
    return backup


def make_switcher(cfg: PipelineConfig, settings: dict[str, Any] | None = None) -> Switcher:
    """The configured switcher: its config, with the grid's chosen `settings` over it, and the
    pipeline's ``min_components`` / ``latch`` where it has such fields (a switcher without
    them, e.g. ``progress``, gets only what it declares)."""
    host = get_host()
    ref = cfg.switcher
    fields = host.config_model("switcher", ref.name).model_fields
    merged: dict[str, Any] = {"min_components": cfg.grid.min_components, "latch": cfg.latch}
    merged.update(ref.config)
    merged.update(settings or {})
    sw: Switcher = host.create(
        "switcher", ref.name, **{k: v for k, v in merged.items() if k in fields}
    )
    return sw
