"""Building a cell's components (simulator, estimator of size k, backup) from a `PipelineConfig`."""

from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from ..interfaces import BackupController, TaskEnv, UncertaintyEstimator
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


def make_switcher(cfg: PipelineConfig, window: int, n_peaks: int) -> Any:
    """The configured switcher with the calibrated window and n_peaks, where it has them
    (a switcher without such settings, e.g. ``progress``, gets only those it declares)."""
    host = get_host()
    fields = host.config_model("switcher", cfg.switcher).model_fields
    settings = {
        "window": window,
        "n_peaks": n_peaks,
        "min_components": cfg.grid.min_components,
        "latch": cfg.latch,
    }
    return host.create(
        "switcher", cfg.switcher, **{k: v for k, v in settings.items() if k in fields}
    )
